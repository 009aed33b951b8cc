"""bench.latency --quick end to end (structure of the JSON and Markdown, no timing assertions), and its
pure helpers against hand-made cases."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from bench.latency import STAGES, parse_hoe_infer_summary, person_slots

REPO = Path(__file__).resolve().parents[1]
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
    assert set(res) >= {"machine", "settings", "hoe", "detector", "pipeline", "targets"}
    assert res["machine"]["cpus"] >= 1 and len(res["machine"]["loadavg_start"]) == 3
    hoe = res["hoe"]
    for name in ("torch_fp32", "ort_fp32", "ort_fp32_kp", "ort_int8_dyn", "ort_int8_qdq_s8"):
        assert name in hoe and f"{name}@b3" in hoe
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


def test_quick_json_pipeline_runs(quick_run):
    res, _, _ = quick_run
    runs = res["pipeline"]
    workers = [r for r in runs if r["runner"] == "bench worker"]
    assert {r["persons"] for r in workers} == {1, 3}
    for r in workers:
        assert r["mode"] == "every-frame" and r["fps"] > 0 and r["frames"] == 12
        assert set(r["stages_ms"]) == set(STAGES) and all(v >= 0 for v in r["stages_ms"].values())
        assert r["stages_ms"]["hoe"] > 0 and r["stages_ms"]["detect"] > 0
        assert r["persons_per_frame"] == r["persons"]  # exactly that many boxes every frame
        assert r["orientation_coverage"] == 1.0  # every person estimated on every frame
        assert r["crops"] == r["persons"] * r["frames"] and r["hoe_calls"] == r["frames"]
        assert r["standin_own_detections"] == 0  # the stand-in network itself reports nothing
        assert 0 < r["peak_rss_mb"] < 4000 and r["torch_loaded"] is False
    clis = [r for r in runs if r["runner"] == "hoe-infer"]
    # onnxruntime always; OpenVINO with the static int8 file when openvino is installed
    from runtime.backend_openvino import openvino_available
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


def test_person_slots_follow_blobs_and_fill_gaps():
    frames = {
        0: [[0, 0, 10, 20, 1.0]],  # only one person: frame 0 gets the first complete frame's boxes
        1: [[100, 0, 110, 20, 0.9], [1, 0, 11, 20, 0.5]],
        2: [[2, 0, 12, 20, 0.4], [102, 0, 112, 20, 0.95]],  # order and scores changed: slots follow by IoU
        3: [[103, 0, 113, 20, 0.9]],  # slot of the left person keeps its last box
    }
    slots = person_slots(frames, 4, 2)
    assert slots[0] == slots[1]
    assert slots[1] == [[1, 0, 11, 20, 0.5], [100, 0, 110, 20, 0.9]]
    assert slots[2] == [[2, 0, 12, 20, 0.4], [102, 0, 112, 20, 0.95]]
    assert slots[3] == [[2, 0, 12, 20, 0.4], [103, 0, 113, 20, 0.9]]  # not two slots on one person
    with pytest.raises(RuntimeError):
        person_slots(frames, 4, 3)


def test_parse_hoe_infer_summary():
    text = ("hoe-infer: 300 frames, 5 persons (unique track ids), 900 HOE crops in 300 calls, 27.4 FPS "
            "(36.5 ms/frame)\n  mean per call: decode 1.2 ms x300 | detect 0.0 ms x300 | hoe 20.5 ms x300\n")
    out = parse_hoe_infer_summary(text)
    assert out == {"frames": 300, "fps": 27.4, "stages_ms": {"decode": 1.2, "detect": 0.0, "hoe": 20.5}}
