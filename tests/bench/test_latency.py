"""bench.latency --quick end to end (structure of the JSON and Markdown, no timing assertions), its pure
helpers against hand-made cases, the stand-in detector against YOLOX-nano's published size, and the command
without openvino and with a missing video."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench.latency.clip import person_slots
from bench.latency.pipeline_runs import (
    STAGES,
    StandInPersons,
    cli_runs,
    fastest_faithful,
    parse_hoe_infer_summary,
    pipeline_specs,
)
from runtime.detect.boxes import ExternalBoxes
from runtime.detect.yolox import num_anchors
from runtime.errors import HoeError
from runtime.types import Detections, Frame

REPO = Path(__file__).resolve().parents[2]
DRIFT_KEYS = {"max_abs_prob", "argmax_equal", "argmax_within_1_bin", "continuous_deg_max", "continuous_deg_mean",
              "max_abs_conf"}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("latency")
    cmd = [sys.executable, "-m", "bench.latency", "--quick", "--video", "generated", "--cache", str(out / "cache"),
           "--json", str(out / "lat.json"), "--markdown", str(out / "lat.md")]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "lat.json").read_text()), (out / "lat.md").read_text(), proc.stdout


def test_quick_json_hoe_entries(quick_run):
    res, _, _ = quick_run
    assert set(res) >= {"machine", "settings", "hoe", "detector", "pipeline", "targets", "floor"}
    assert res["machine"]["cpus"] >= 1 and len(res["machine"]["loadavg_start"]) == 3
    hoe = res["hoe"]
    for name in ("torch_fp32", "torch_fp32_1t", "ort_fp32", "ort_fp32_kp", "ort_int8_dyn", "ort_int8_qdq_s8"):
        assert name in hoe and f"{name}@b3" in hoe
    for batch, suffix in ((1, ""), (3, "@b3")):  # the reference: the faster PyTorch of 2 threads and 1
        refs = {k: hoe[k + suffix]["median_ms"] for k in ("torch_fp32", "torch_fp32_1t")}
        fastest = min(refs, key=refs.get)
        for key, e in hoe.items():
            if e["batch"] == batch and not e["heatmaps"]:
                assert e["speedup_reference"] == fastest
                assert e["speedup_vs_torch"] == pytest.approx(refs[fastest] / e["median_ms"], rel=0.01, abs=0.006)
    for key, e in hoe.items():
        assert e["batch"] == (3 if key.endswith("@b3") else 1)
        assert key.split("@")[0] == e["variant"]
        assert 0 < e["min_ms"] <= e["median_ms"] <= e["p90_ms"]
        assert e["per_crop_ms"] == pytest.approx(e["median_ms"] / e["batch"], abs=0.01)
        assert e["runs"] >= 2 and e["speedup_vs_torch"] > 0
        if e["variant"] == "torch_fp32":
            assert e["drift"] is None  # the reference itself
            continue
        d = e["drift"]
        assert set(d) == DRIFT_KEYS
        assert 0 <= d["max_abs_prob"] <= 1 and 0 <= d["max_abs_conf"] <= 1
        assert 0 <= d["argmax_equal"] <= d["argmax_within_1_bin"] <= 1
        assert 0 <= d["continuous_deg_mean"] <= d["continuous_deg_max"] <= 180
    assert hoe["ort_fp32"]["drift"]["max_abs_prob"] < 1e-4  # same fp32 graph: parity, not drift
    assert hoe["ort_int8_dyn"]["drift"]["max_abs_prob"] > 0  # int8 really differs


def test_quick_json_floor_and_ratios(quick_run):
    res, _, _ = quick_run
    floor, hoe = res["floor"], res["hoe"]
    n = res["settings"]["gemm_size"]
    assert floor["gemm_size"] == n == 512 and floor["gemm_flop"] == 2 * 512 ** 3
    # the tiny model's FLOPs without heatmaps, by hand (export/model.py CONFIGS["tiny"]: width 128, 4 blocks,
    # 192 tokens, MLP 4x, 72 bins, confidence 64-channel convs 4x4 stride 2 on the 16x12 map, then 64 -> 1)
    t, c = 192, 128
    by_hand = {"linear": 2 * (4 * t * c * (3 * c + c + 4 * c + 4 * c) + c * 72 + 64),
               "patch_embed": 2 * t * c * 3 * 16 * 16,
               "conf_conv": 2 * (8 * 6 * 64 * c * 16 + 4 * 3 * 64 * 64 * 16),
               "attention": 2 * 4 * 2 * t * t * c}
    assert floor["model"]["by_kind"] == by_hand
    assert floor["model"]["flop_per_crop"] == sum(by_hand.values())
    probes = {"torch_fp32", "ort_fp32", "ort_int8"}
    from runtime.engine.openvino import openvino_available
    if openvino_available():
        probes |= {"ov_f32", "ov_bf16", "ov_int8"}
    assert set(floor["gflops"]) == probes == set(floor["floor_ms_per_crop"]) == set(floor["blocks"]["b1"])
    assert set(floor["blocks"]) == {"b1", "b3"}
    for prec, m in floor["machine"].items():  # the best probe of each precision
        same = {k: r for k, r in floor["gflops"].items() if floor["precision"][k] == prec}
        assert m["gflops"] == max(same.values()) and same[m["probe"]] == m["gflops"]
    assert set(floor["machine"]) == set(floor["precision"].values())
    for k, rate in floor["gflops"].items():
        assert floor["precision"][k] == {"ov_bf16": "bf16", "ort_int8": "int8", "ov_int8": "int8"}.get(k, "fp32")
        assert 0 < rate <= floor["gflops_best"][k]
        assert floor["floor_ms_per_crop"][k] == pytest.approx(floor["model"]["flop_per_crop"] / rate / 1e6, rel=1e-3,
                                                                 abs=1e-3)  # kept to 0.001 ms
        for block in floor["blocks"].values():
            e = block[k]
            assert e["gflops"] == pytest.approx(2 * n ** 3 / e["median_ms"] / 1e6, rel=0.02)
            assert e["runs"] >= 2 and e["load"]["other_cpu_share"] is not None
    for key, e in hoe.items():
        if e["heatmaps"] or e["variant"] == "torch_fp32_1t":
            # the floor counts no heatmap branch, and the probes run on every CPU (not one thread)
            assert e["floor_ms"] is None and e["x_floor"] is None
            continue
        rates = {k: v["gflops"] for k, v in floor["blocks"][f"b{e['batch']}"].items()}
        if e["variant"] == "ort_fp32":  # every kind at the onnxruntime fp32 rate
            assert e["floor_ms"] == pytest.approx(
                e["batch"] * floor["model"]["flop_per_crop"] / rates["ort_fp32"] / 1e6, rel=1e-3, abs=1e-3)
        assert e["x_floor"] == pytest.approx(e["median_ms"] / e["floor_ms"], rel=0.02)
        assert e["machine_floor_ms"] <= e["floor_ms"] + 1e-3  # the CPU's best rates are at least its engine's
        assert e["x_bf16_floor"] == pytest.approx(e["per_crop_ms"] / e["bf16_floor_ms_per_crop"], rel=0.02)
    torch_ms = min(hoe["torch_fp32"]["median_ms"], hoe["torch_fp32_1t"]["median_ms"])
    for r in res["pipeline"]:
        assert r["torch_crop_ms"] == torch_ms
        assert r["x_torch_crop"] == pytest.approx(r["ms_per_frame"] / torch_ms, rel=0.01)
        assert r["ms_per_frame"] == pytest.approx(1000 / r["fps"], rel=0.05)
    ratio_targets = [c for c in res["targets"] if "bound" in c or "torch_fps" in c]
    assert any("8x" in c["target"] for c in ratio_targets) and any("0.4x" in c["target"] for c in ratio_targets)
    assert any("bf16 floor" in c["target"] for c in ratio_targets)
    for c in ratio_targets:
        assert isinstance(c["pass"], bool) and c.get("reachable") in (True, False, None)


def test_quick_json_detector_kinds(quick_run):
    res, _, _ = quick_run
    kinds = {k.split("/")[0]: e for k, e in res["detector"].items() if k.endswith("pre+post only (constant network)")}
    assert set(kinds) == {"yolox", "ultralytics", "ultralytics-nms", "rtmdet"}
    from bench.detector_standins import PERSONS
    for e in kinds.values():  # every kind decodes its stand-in's persons (and only them) on the clip's frame
        assert e["detections"] == len(PERSONS) and 0 < e["median_ms"] <= e["p90_ms"] and e["runs"] >= 2


def test_quick_json_pipeline_runs(quick_run):
    res, _, _ = quick_run
    runs = res["pipeline"]
    workers = [r for r in runs if r["runner"] == "bench worker"]
    assert {r["persons"] for r in workers} == {1, 3, "all"}
    every = [r for r in workers if r["persons"] == "all" and r["mode"] == "every-frame"]  # every box, each frame
    assert len(every) == 1 and every[0]["orientation_coverage"] == 1.0 and every[0]["persons_per_frame"] > 1
    budget = [r for r in workers if r["mode"] == "budget"]  # --target-fps 25 on every walker, nearest followed
    assert len(budget) == 1 and budget[0]["target_fps"] == 25.0 and budget[0]["persons"] == "all"
    assert budget[0]["target_frames"] > 0 and 0.0 < budget[0]["target_hoe_share"] <= 1.0
    assert any(c["target"].startswith("--target-fps 25") for c in res["targets"])
    workers = [r for r in workers if r["persons"] != "all"]
    for r in workers:
        assert r["mode"] == "every-frame" and r["fps"] > 0 and r["frames"] == 12
        assert set(r["stages_ms"]) == set(STAGES) and all(v >= 0 for v in r["stages_ms"].values())
        assert r["stages_ms"]["hoe"] > 0 and r["stages_ms"]["detect"] > 0
        # exactly that many boxes every frame, each person reported from its second detection (the tracker's
        # birth rule): nobody on frame 0, everybody after
        n = r["frames"] - 1
        assert r["persons_per_frame"] == pytest.approx(r["persons"] * n / r["frames"], abs=1e-3)
        assert r["orientation_coverage"] == 1.0  # every reported person estimated on every frame
        assert r["crops"] == r["persons"] * n and r["hoe_calls"] == n
        assert r["standin_own_detections"] == 0  # the stand-in network itself reports nothing
        assert 0 < r["peak_rss_mb"] < 4000 and r["torch_loaded"] is False
    clis = [r for r in runs if r["runner"] == "hoe-infer"]
    # onnxruntime always; OpenVINO with the static int8 file when openvino is installed
    from runtime.engine.openvino import openvino_available
    assert [r["variant"] for r in clis] == ["ort_int8_dyn"] + (["ov_int8_bf16"] if openvino_available() else [])
    for cli in clis:
        assert cli["exit"] == 0 and cli["frames"] == 12 and cli["fps"] > 0
        assert cli["torch_loaded"] is False and cli["peak_rss_mb"] > 0
        assert {"decode", "hoe", "write"} <= set(cli["stages_ms"])


def test_quick_targets_markdown_and_table(quick_run):
    res, md, stdout = quick_run
    targets = {c["target"] for c in res["targets"]}
    assert any("12 ms" in t for t in targets) and any("25 FPS" in t for t in targets)
    assert all(isinstance(c["pass"], bool) for c in res["targets"])
    assert "| variant | batch | median ms" in md and "## Pipeline" in md
    for key in res["hoe"]:
        assert f"| {res['hoe'][key]['variant']}" in md
    assert "torch_fp32" in stdout and "3 person(s)" in stdout and "target:" in stdout


def write_jsonl(path: Path, frames: dict) -> Path:
    path.write_text("".join(json.dumps({"frame": i, "boxes": b}) + "\n" for i, b in frames.items()))
    return path


def test_person_slots_follow_blobs_and_fill_gaps(tmp_path):
    frames = {
        0: [[0, 0, 10, 20, 1.0]],  # only one person: frame 0 gets the first complete frame's boxes
        1: [[100, 0, 110, 20, 0.9], [1, 0, 11, 20, 0.5]],
        2: [[2, 0, 12, 20, 0.4], [102, 0, 112, 20, 0.95]],  # order and scores changed: slots follow by IoU
        3: [[103, 0, 113, 20, 0.9]],  # slot of the left person keeps its last box
    }
    boxes = ExternalBoxes(write_jsonl(tmp_path / "blobs.jsonl", frames))
    slots = person_slots(boxes, 4, 2)
    assert slots[0] == slots[1]
    # slot 0 follows the frame-0 person by IoU (0.82), slot 1 takes the other blob
    assert slots[1] == [[1, 0, 11, 20, pytest.approx(0.5)], [100, 0, 110, 20, pytest.approx(0.9)]]
    assert slots[2] == [[2, 0, 12, 20, pytest.approx(0.4)], [102, 0, 112, 20, pytest.approx(0.95)]]
    assert slots[3] == [[2, 0, 12, 20, pytest.approx(0.4)], [103, 0, 113, 20, pytest.approx(0.9)]]  # not two on one
    with pytest.raises(HoeError):
        person_slots(boxes, 4, 3)


class CountingDetector:
    """Stands in for YoloxDetector: records the images it was given, finds nothing."""

    def __init__(self):
        self.images, self.warmups = [], []

    def __call__(self, frame):
        self.images.append(frame.image)
        return Detections.empty()

    def warmup(self, frame_hw, runs=2):
        self.warmups.append((frame_hw, runs))


def test_standin_persons_runs_the_network_then_returns_the_files_boxes(tmp_path):
    boxes = ExternalBoxes(write_jsonl(tmp_path / "b.jsonl", {5: [[1, 2, 30, 40, 0.7]]}))
    det = CountingDetector()
    source = StandInPersons(det, boxes)
    image = np.zeros((48, 64, 3), np.uint8)
    out = source(Frame(image, index=5, time_s=0.5))
    assert out.boxes.tolist() == [[1, 2, 30, 40]] and out.scores.tolist() == pytest.approx([0.7])
    assert len(source(Frame(image, index=6, time_s=0.6))) == 0  # no line for frame 6: no persons
    assert len(det.images) == 2 and det.images[0] is image  # the network ran on every frame's own image
    assert source.own_detections == 0
    source.warmup((48, 64), 3)
    assert det.warmups == [((48, 64), 3)]


def test_standin_network_has_yolox_nano_size_and_output():
    torch = pytest.importorskip("torch")
    from bench.latency.standin import YoloxNano

    net = YoloxNano().eval()
    # YOLOX's model zoo lists YOLOX-Nano at 0.91 M parameters
    assert sum(p.numel() for p in net.parameters()) / 1e6 == pytest.approx(0.91, abs=0.005)
    with torch.no_grad():
        out = net(torch.zeros(1, 3, 416, 416))
    assert tuple(out.shape) == (1, num_anchors((416, 416)), 85) == (1, 3549, 85)


def test_pipeline_specs_and_cli_runs_without_openvino(tmp_path):
    files = {"int8_dyn": tmp_path / "int8_dyn.onnx", "qdq_s8": tmp_path / "qdq_s8.onnx"}
    slots = {1: tmp_path / "slots1.jsonl", 3: tmp_path / "slots3.jsonl", "all": tmp_path / "blobs.jsonl"}
    args = (files, tmp_path / "det.onnx", tmp_path / "v.avi", slots, (576, 768), 12, tmp_path)
    full = pipeline_specs(False, {"torch_fp32", "ort_int8_dyn"}, *args)
    assert [s["tag"] for s in full] == ["ort-1p", "ort-3p", "ort-all", "rr-3p"]
    assert {s["hoe_backend"] for s in full} == {s["detector_backend"] for s in full} == {"onnxruntime"}
    assert [s["persons"] for s in full] == [1, 3, "all", 3] and full[3]["max_crops"] == 1
    assert full[2]["boxes"] == str(slots["all"])
    assert [s["tag"] for s in pipeline_specs(True, {"torch_fp32"}, *args)] == ["ort-1p", "ort-3p"]
    ov = pipeline_specs(True, {"ov_int8", "ov_int8_bf16"}, *args)
    assert [(s["tag"], s["hoe_backend"], s["hoe_precision"]) for s in ov] == [
        ("best-1p", "openvino", "bf16"), ("best-3p", "openvino", "bf16"), ("best-all", "openvino", "bf16")]
    assert [r[0] for r in cli_runs(files, have_openvino=False)] == ["hoe-infer-3p"]
    assert [r[3] for r in cli_runs(files, have_openvino=True)] == ["cpu", "openvino"]


def run_without_openvino(tmp_path, code: str) -> subprocess.CompletedProcess:
    """``python -c code`` with ``import openvino`` failing (a sitecustomize sets sys.modules['openvino'] = None)."""
    site = tmp_path / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text("import sys\nsys.modules['openvino'] = None\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(REPO)])}
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=120)


def test_openvino_variants_skipped_with_one_line_when_openvino_is_missing(tmp_path):
    code = ("import json, sys\n"
            "from bench.latency.variants import available_variants\n"
            "from runtime.engine.openvino import openvino_available\n"
            "assert not openvino_available()\n"
            "for quick, names in ((False, None), (True, None), (False, ['ov_int8', 'ort_int8_dyn'])):\n"
            "    print(json.dumps([v.name for v in available_variants(quick, names)]))\n"
            "    print('--', file=sys.stderr, flush=True)\n")
    proc = run_without_openvino(tmp_path, code)
    assert proc.returncode == 0, proc.stderr
    full, quick, named = (json.loads(line) for line in proc.stdout.splitlines())
    from bench.latency.variants import VARIANTS

    cpu_non_ov = [v.name for v in VARIANTS if v.backend != "openvino" and v.device == "cpu"]
    assert full == cpu_non_ov
    assert quick == [v.name for v in VARIANTS if v.quick and v.backend != "openvino"]
    assert named == ["torch_fp32", "torch_fp32_1t", "ort_int8_dyn"]  # the PyTorch references always
    blocks = proc.stderr.split("--\n")[:3]
    for block, skipped in zip(blocks, (["ov_fp32", "ov_int8_kp"], ["ov_int8", "ov_int8_bf16"], ["ov_int8"])):
        lines = block.splitlines()
        assert len(lines) == 1 and "openvino is not installed" in lines[0] and "Traceback" not in block
        assert all(name in lines[0] for name in skipped)
    assert "ov_int8_bf16" not in blocks[2]  # only the asked-for variants are named


def test_missing_video_is_one_error_line_and_exit_1(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bench.latency", "--video", str(tmp_path / "nope.avi"),
                           "--cache", str(tmp_path / "cache")], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "nope.avi" in errors[0] and "Traceback" not in proc.stderr


def test_parse_hoe_infer_summary():
    text = ("hoe-infer: 300 frames, 5 persons (unique track ids), 900 HOE crops in 300 calls, 27.4 FPS "
            "(36.5 ms/frame)\n  mean per call: decode 1.2 ms x300 | detect 0.0 ms x300 | hoe 20.5 ms x300\n")
    out = parse_hoe_infer_summary(text)
    assert out == {"frames": 300, "fps": 27.4, "stages_ms": {"decode": 1.2, "detect": 0.0, "hoe": 20.5}}


def test_floor_of_a_mixed_precision_variant_by_hand():
    from bench.latency.floor import floor_ms, variant_precision

    flops = {"by_kind": {"linear": 8e9, "patch_embed": 1e8, "conf_conv": 1e8, "attention": 8e8}}
    rates = {"ov_int8": 1000.0, "ov_bf16": 500.0, "ov_f32": 100.0}  # GFLOP/s
    # int8 for linear + convolutions (8.2 GFLOP at 1 TFLOP/s = 8.2 ms), attention bf16 (0.8 at 0.5 = 1.6 ms)
    assert floor_ms("ov_int8_bf16", 3, flops, rates) == pytest.approx(3 * (8.2 + 1.6))
    assert floor_ms("ov_int8", 1, flops, rates) == pytest.approx(8.2 + 8.0)  # attention at the f32 rate
    assert floor_ms("ov_int8_nope", 1, flops, rates) == pytest.approx(8.1 + 1.0 + 8.0)  # patch embed f32 too
    assert floor_ms("ov_bf16", 2, flops, rates) == pytest.approx(2 * 9.0 / 0.5)
    assert floor_ms("ort_fp32", 1, flops, rates) is None  # its probe was not measured
    # the CPU's floor takes each precision at its best probe: onnxruntime's int8 GEMM at 2 TFLOP/s here
    rates["ort_int8"] = 2000.0
    assert floor_ms("ov_int8_bf16", 1, flops, rates, machine=True) == pytest.approx(4.1 + 1.6)
    assert floor_ms("ov_int8_bf16", 1, flops, rates) == pytest.approx(8.2 + 1.6)  # its own engine: unchanged
    assert floor_ms("ort_cuda_fp32", 1, flops, rates) is None  # no CPU floor for a GPU variant
    assert [variant_precision(v) for v in ("ov_int8_bf16", "ov_bf16", "ort_fp32", "ort_int8_dyn")] == [
        "int8", "bf16", "fp32", "int8"]


def _u8s8_pairs_saturated(u: np.ndarray, b: np.ndarray) -> np.ndarray:
    """u (int, 0..255) @ b (int8) the way onnxruntime's u8 x s8 kernel computes it on AVX2 without VNNI
    (vpmaddubsw): each pair of adjacent products is added in int16 with saturation, then the pairs are summed
    in int32. A second formulation of the product, exact where no pair saturates."""
    prod = u.astype(np.int32)[:, :, None] * b.astype(np.int32)[None, :, :]
    return np.clip(prod[:, 0::2] + prod[:, 1::2], -32768, 32767).sum(1)


def test_gemm_probe_graphs_compute_the_product(tmp_path):
    """Each probe file really multiplies A by its constant B (checked with numpy on onnxruntime), so a probe
    cannot report a rate for work it skips. On an AVX2 host without VNNI the int8 kernels saturate pairs of
    products in int16 (the full-range weights here do saturate), so there the int8 probes must match that
    formulation exactly instead."""
    import onnx
    import onnxruntime as ort
    from onnx import numpy_helper

    from bench.latency.floor import gemm_files
    from runtime.engine.session import session_options

    files = gemm_files(tmp_path, 32)
    rng = np.random.default_rng(3)
    a32 = rng.standard_normal((32, 32)).astype(np.float32)
    a8 = rng.integers(0, 256, (32, 32)).astype(np.uint8)
    for kind, a in (("fp32", a32), ("matmulinteger", a8), ("qdq", a32)):
        model = onnx.load(str(files[kind]))
        w = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
        # the engine's options: once an earlier test made onnxruntime's process-wide pool, a plain session is refused
        y = ort.InferenceSession(str(files[kind]), sess_options=session_options(),
                                 providers=["CPUExecutionProvider"]).run(None, {"A": a})[0]
        if kind == "fp32":
            np.testing.assert_allclose(y, a @ w["B"], rtol=1e-4, atol=1e-4)
        elif kind == "matmulinteger":
            assert y.dtype == np.int32 and int(w["a_zp"]) == 128 and int(w["b_zp"]) == 0
            b = w["B"].astype(np.int32)
            exact = (a.astype(np.int32) - 128) @ b
            if not np.array_equal(y, exact):
                np.testing.assert_array_equal(y, _u8s8_pairs_saturated(a, b) - 128 * b.sum(0)[None, :])
        else:  # A rounded to its int8 grid (scale 4/127, saturating), B dequantized per output channel
            q = np.clip(np.round(a / w["a_scale"]), -128, 127)
            scale = w["a_scale"] * w["b_scale"]
            exact = (q * w["a_scale"]) @ (w["Bq"].astype(np.float32) * w["b_scale"])
            if not np.allclose(y, exact, rtol=1e-4, atol=1e-3):  # AVX2: int8 A shifted to u8 (+128) first
                b = w["Bq"].astype(np.int32)
                sat = _u8s8_pairs_saturated(q.astype(np.int32) + 128, b) - 128 * b.sum(0)[None, :]
                np.testing.assert_allclose(y, sat * scale, rtol=1e-4, atol=1e-3)


def test_person_heights_at_input_sizes_hand_computed(tmp_path):
    from bench.detector_standins import person_heights_at

    boxes = tmp_path / "b.jsonl"  # heights 40, 60, 80 px in a 576 x 768 frame
    boxes.write_text('{"frame": 0, "boxes": [[0, 0, 10, 40, 1.0], [0, 0, 10, 60, 1.0]]}\n'
                     '{"frame": 1, "boxes": [[5, 10, 20, 90, 0.9]]}\n{"frame": 2, "boxes": []}\n')
    got = person_heights_at(boxes, (576, 768), sizes=(416, 320), thresholds=(24, 32))
    # 416: ratio 416/768 = 0.5417 -> 21.7, 32.5, 43.3 px; 320: 0.4167 -> 16.7, 25.0, 33.3 px
    assert got[416]["ratio"] == 0.5417 and got[320]["ratio"] == 0.4167 and got[416]["boxes"] == 3
    assert got[416]["below"] == {24: round(1 / 3, 4), 32: round(1 / 3, 4)}
    assert got[320]["below"] == {24: round(1 / 3, 4), 32: round(2 / 3, 4)}
    assert got[320]["median_px"] == 25.0


def test_fastest_faithful_skips_a_fast_file_that_drifts():
    """By hand: int8 is fastest but moves a probability by 0.012 (the AVX2 int16 saturation); 7-bit is next
    and within 0.005 at batch 1 and 3; fp32 is slower; torch and heatmap variants never count; a variant
    without its batch-3 drift is not known to be faithful."""
    def e(ms, prob, backend="onnxruntime", heatmaps=False):
        return {"median_ms": ms, "backend": backend, "device": "cpu", "heatmaps": heatmaps,
                "drift": None if prob is None else {"max_abs_prob": prob, "argmax_within_1_bin": 0.5}}
    hoe = {"torch_fp32": e(120.0, None, backend="torch"),
           "ort_int8_dyn": e(55.0, 0.012), "ort_int8_dyn@b3": e(150.0, 0.012),
           "ort_int8_dyn_rr": e(57.0, 0.0012), "ort_int8_dyn_rr@b3": e(160.0, 0.004),
           "ort_int8_dyn_kp": e(40.0, 0.0, heatmaps=True), "ort_int8_dyn_kp@b3": e(100.0, 0.0, heatmaps=True),
           "ort_fp32": e(90.0, 0.0), "ort_fp32@b3": e(250.0, 0.0),
           "ort_fp16": e(50.0, 0.0)}  # no batch-3 entry
    assert fastest_faithful(hoe) == "ort_int8_dyn_rr"
    hoe["ort_int8_dyn_rr@b3"]["drift"]["max_abs_prob"] = 0.006
    assert fastest_faithful(hoe) == "ort_fp32"
    assert fastest_faithful({"torch_fp32": e(1.0, None, backend="torch")}) is None
