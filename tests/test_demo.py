"""The README's main job (demo/) end to end: the shipped model on the synthetic clip (outputs, table, picture,
exit code), the retrain path at toy size, the shipped file's hash, and (slow, opt-in) a full retrain.

The demo runs in a subprocess: hoe-infer creates onnxruntime's process-wide thread pool, which must not leak
into the pytest process (plain onnxruntime sessions made by later tests would then be refused).

The references here are independent of demo/: the angular error and the per-phase means are computed again
from results.jsonl and gt.json with plain Python, the picture is read back with OpenCV and its pixels looked
up where results.jsonl's values must have been drawn, and the hash with hashlib over the file."""
import hashlib
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import pytest

from conftest import REPO

SHIPPED = REPO / "models" / "demo_tiny.onnx"
# Until the shipped file is committed the demo trains the recipe's model itself (demo.job.choose_model), too slow
# for a test: the run below then trains the --quick toy model instead, and the shipped-file tests skip.
needs_shipped = pytest.mark.skipif(not SHIPPED.exists(), reason="models/demo_tiny.onnx is not in this checkout")


def run_demo(out: Path, cache: Path, models: Path, **kw) -> subprocess.CompletedProcess:
    """demo.job.run in a fresh process, the official checkpoint and YOLOX looked for in an empty folder."""
    extra = "".join(f", {k}={v!r}" for k, v in kw.items())
    code = textwrap.dedent(f"""
        from pathlib import Path
        from demo.job import run
        from runtime.errors import guarded_main
        raise SystemExit(guarded_main(lambda _: run(Path({str(out)!r}), Path({str(cache)!r}),
                                                    official=Path({str(models / "parthoe_s.pth")!r}),  # absent
                                                    yolox=Path({str(models / "yolox_nano.onnx")!r}){extra})))
    """)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=REPO)


@pytest.fixture(scope="module")
def shipped_run(tmp_path_factory):
    """The demo as scripts/demo.sh runs it: the shipped model, no training."""
    root = tmp_path_factory.mktemp("demo")
    res = run_demo(root / "out", root / "cache", root / "models", **({} if SHIPPED.exists() else {"quick": True}))
    return root / "out", res


def angle_error(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def reference_table(out: Path) -> dict:
    """{phase: {field: (mae, n)}} and "whole clip", recomputed from the files: the first reported person of
    each frame where the figure is visible, each field over the frames where it is not null."""
    gt = json.loads((out / "clip" / "gt.json").read_text())["frames"]
    first = {}
    for line in (out / "results.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if rec["persons"]:
            first[rec["frame"]] = rec["persons"][0]
    errors: dict = {}
    for g in gt:
        p = first.get(g["frame"])
        if g["box"] is None or p is None:
            continue
        for field in ("deg_continuous", "gated_deg", "smoothed_deg"):
            if p[field] is not None:
                e = angle_error(p[field], g["deg"])
                errors.setdefault(g["phase"], {}).setdefault(field, []).append(e)
                errors.setdefault("whole clip", {}).setdefault(field, []).append(e)
    return {ph: {f: (sum(v) / len(v), len(v)) for f, v in fs.items()} for ph, fs in errors.items()}


def test_shipped_demo_writes_every_output(shipped_run):
    out, res = shipped_run
    assert res.returncode in (0, 4), res.stderr[-3000:]
    gt = json.loads((out / "clip" / "gt.json").read_text())["frames"]
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(records) == len(gt) > 100
    # the clip's own boxes drive the tracker: every visible frame has the person, except the first frame of
    # each new track (a track is reported from its second detection, docs/tracking.md) and slivers under 8 px
    # wide at the pillar's edges (1-7 px of a 40 px figure: no stage matches them to the full-body prediction
    # since the recovery stage is off by default, docs/tracking.md)
    first_seen = {}
    for r in records:
        for p in r["persons"]:
            first_seen.setdefault(p["id"], r["frame"])
    missing = {g["frame"] for g in gt if g["box"] is not None} - {r["frame"] for r in records if r["persons"]}
    slivers = {g["frame"] for g in gt if g["box"] is not None and g["box"][2] - g["box"][0] < 8}
    assert missing - slivers == {f - 1 for f in first_seen.values()}
    assert len(missing & slivers) <= 4 and len(first_seen) <= 2
    cap = cv2.VideoCapture(str(out / "annotated.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(gt)
    cap.release()
    score = json.loads((out / "score.json").read_text())
    assert "not real people" in score["model"]
    assert ("the shipped demo model" in score["model"]) == SHIPPED.exists()
    assert (out / "run.mcap").stat().st_size > 10_000  # foxglove-sdk is in the test install
    assert f"Model used: {score['model']}" in res.stdout
    assert f"foxglove-studio {(out / 'run.mcap').resolve()}" in res.stdout
    for step in ("model", "clip", "hoe-infer", "table and picture"):
        assert re.search(rf"\[demo\] {step}: \d+\.\d s", res.stderr), step
    for name in ("heading.png", "annotated.mp4", "results.jsonl", "run.mcap", "score.json"):
        assert name in res.stdout.split("Outputs:")[1]


def test_the_console_table_matches_the_files(shipped_run):
    out, res = shipped_run
    ref = reference_table(out)
    printed = {}
    for line in res.stdout.splitlines():
        m = re.fullmatch(r"(\w+(?: clip)?)\s+([\d.-]+)\s+([\d.-]+)\s+([\d.-]+)\s+(\d+)", line.strip())
        if m:
            printed[m[1]] = [None if v == "-" else float(v) for v in m.groups()[1:4]] + [int(m[5])]
    gt_phases = list(dict.fromkeys(g["phase"] for g in json.loads((out / "clip" / "gt.json").read_text())["frames"]))
    assert list(printed) == gt_phases + ["whole clip"]
    for phase, fields in ref.items():
        for col, field in enumerate(("deg_continuous", "gated_deg", "smoothed_deg")):
            assert printed[phase][col] == pytest.approx(fields[field][0], abs=0.051), (phase, field)
        assert printed[phase][3] == max(n for _, n in fields.values())


def test_the_exit_code_says_whether_smoothing_helped(shipped_run):
    out, res = shipped_run
    whole = reference_table(out)["whole clip"]
    raw, smoothed = whole["deg_continuous"][0], whole["smoothed_deg"][0]
    last = res.stderr.strip().splitlines()[-1]
    if smoothed > raw:  # today's temporal filter on the shipped model (the temporal issue)
        assert res.returncode == 4
        assert last == (f"error: smoothed heading MAE {smoothed:.1f} deg is worse than raw {raw:.1f} deg on the "
                        f"whole clip: the temporal filter (runtime/heading/temporal.py) makes the heading worse")
    else:
        assert res.returncode == 0 and not last.startswith("error:")


def test_the_smoothing_check_on_constructed_tables():
    from demo.phases import smoothing_check

    def table(raw, smoothed):
        return {"whole clip": {"raw": {"mae": raw, "n": 10}, "gated": {"mae": 1.0, "n": 10},
                               "smoothed": {"mae": smoothed, "n": 10}}}

    assert smoothing_check(table(20.0, 20.0)) is None  # equal is not worse
    assert smoothing_check(table(20.0, 12.5)) is None
    msg = smoothing_check(table(23.04, 25.61))
    assert msg.startswith("smoothed heading MAE 25.6 deg is worse than raw 23.0 deg on the whole clip")
    assert "\n" not in msg
    assert "nothing to compare" in smoothing_check(table(None, None))


def _constructed_run(folder: Path, smoothed_offset: float) -> None:
    """gt.json (10 frames, phases walk and spin, heading 10 * i) and results.jsonl with raw = truth + 2,
    gated = truth and smoothed = truth + smoothed_offset."""
    (folder / "clip").mkdir(exist_ok=True)
    gt = {"frames": [{"frame": i, "time_s": i / 10, "phase": "walk" if i < 5 else "spin", "deg": 10.0 * i,
                      "box": [0, 0, 1, 1]} for i in range(10)]}
    (folder / "clip" / "gt.json").write_text(json.dumps(gt))
    persons = [{"id": 1, "deg": 10.0 * i, "deg_continuous": 10.0 * i + 2, "gated_deg": 10.0 * i,
                "smoothed_deg": 10.0 * i + smoothed_offset, "confidence": 0.5} for i in range(10)]
    lines = [json.dumps({"frame": i, "persons": [p]}) for i, p in enumerate(persons)]
    (folder / "results.jsonl").write_text("\n".join(lines) + "\n")


def test_the_last_step_on_constructed_files_fails_loudly(tmp_path, capsys):
    """demo.job.report (the job after hoe-infer) on hand-made files where the smoothed heading is 90 deg off:
    the table as computed by hand, exit code 4 and one error line; 1 deg off instead, it passes."""
    from demo.job import report
    from demo.phases import phase_table, read_rows

    _constructed_run(tmp_path, 90.0)
    table = phase_table(read_rows(tmp_path / "results.jsonl", tmp_path / "clip" / "gt.json"))
    assert table["walk"]["raw"] == {"mae": 2.0, "n": 5}
    assert table["whole clip"]["gated"] == {"mae": 0.0, "n": 10}
    assert table["whole clip"]["smoothed"] == {"mae": 90.0, "n": 10}
    assert report(tmp_path, tmp_path / "clip", "a test model", "test") == 4
    out, err = capsys.readouterr()
    walk = [line.split() for line in out.splitlines() if line.startswith("walk")]
    assert walk == [["walk", "2.0", "0.0", "90.0", "5"]]
    assert err.strip().splitlines()[-1] == (
        "error: smoothed heading MAE 90.0 deg is worse than raw 2.0 deg on the whole clip: the temporal filter "
        "(runtime/heading/temporal.py) makes the heading worse")
    assert (tmp_path / "heading.png").stat().st_size > 10_000
    _constructed_run(tmp_path, 1.0)
    assert report(tmp_path, tmp_path / "clip", "a test model", "test") == 0
    assert "error:" not in capsys.readouterr().err


def _colour_near(img, x: int, y: int, colours: list[tuple[int, int, int]], r: int = 2) -> bool:
    patch = img[max(0, y - r): y + r + 1, max(0, x - r): x + r + 1].reshape(-1, 3)
    return any((patch == c).all(axis=1).any() for c in colours)


def test_heading_png_shows_the_results(shipped_run):
    out, _ = shipped_run
    png = out / "heading.png"
    assert png.stat().st_size > 20_000
    img = cv2.imread(str(png))
    meta = json.loads((out / "heading.json").read_text())
    assert img.shape == (meta["size"][1], meta["size"][0], 3) == (760, 1280, 3)
    ax = meta["axes"]
    (x0, x1), (t0, t1) = ax["x_px"], ax["t_s"]
    (ht, hb), (ct, cb) = ax["heading_y_px"], ax["confidence_y_px"]
    gt = json.loads((out / "clip" / "gt.json").read_text())["frames"]
    first = {}
    for line in (out / "results.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if rec["persons"]:
            first[rec["frame"]] = rec["persons"][0]
    times = {g["frame"]: g["time_s"] for g in gt}
    # the series plotted are results.jsonl's and gt.json's values, frame by frame
    want = {"gt": [[g["frame"], g["time_s"], g["deg"]] for g in gt if g["box"] is not None],
            "gt_hidden": [[g["frame"], g["time_s"], g["deg"]] for g in gt if g["box"] is None]}
    for name, field in (("raw", "deg_continuous"), ("gated", "gated_deg"), ("smoothed", "smoothed_deg"),
                        ("confidence", "confidence")):
        want[name] = [[f, times[f], p[field]] for f, p in sorted(first.items()) if p[field] is not None]
    assert meta["series"] == want
    assert [p[0] for p in meta["phases"]] == list(dict.fromkeys(g["phase"] for g in gt))
    # ... and the picture has each series' colour where each value sits (or the colour of a series drawn over it,
    # or the panel frame at the panel's edge)
    colours = {k: tuple(v) for k, v in meta["colours_bgr"].items()}
    order = ["gt", "raw", "gated", "smoothed"]
    frame_colour = (40, 40, 40)
    for name in order:
        above = [colours[n] for n in order[order.index(name):]]
        for _, t, v in want[name]:
            x = round(x0 + (t - t0) / (t1 - t0) * (x1 - x0))
            y = round(hb - v / 360.0 * (hb - ht))
            edge = [frame_colour] if min(abs(y - ht), abs(y - hb)) <= 2 else []
            assert _colour_near(img, x, y, above + edge), (name, t, v)
    for _, t, c in want["confidence"]:
        x = round(x0 + (t - t0) / (t1 - t0) * (x1 - x0))
        y = round(cb - c * (cb - ct))
        assert _colour_near(img, x, y, [colours["confidence"], frame_colour]), (t, c)


@needs_shipped
def test_the_shipped_model_is_the_recorded_file():
    from demo.job import SHIPPED_HELD_OUT_MAE, SHIPPED_SHA256

    sha = hashlib.sha256(SHIPPED.read_bytes()).hexdigest()
    assert sha == SHIPPED_SHA256
    assert 1_000_000 < SHIPPED.stat().st_size < 10_000_000  # "a few MB"
    doc = (REPO / "docs" / "training.md").read_text()
    section = doc.split("## The shipped demo model")[1].split("\n## ")[0]
    assert sha in section and f"{SHIPPED_HELD_OUT_MAE:.2f} deg" in section


@needs_shipped
def test_a_changed_shipped_file_is_refused(tmp_path):
    from demo.job import SHIPPED_SHA256, shipped_model
    from runtime.errors import HoeError

    copy = tmp_path / "demo_tiny.onnx"
    data = bytearray(SHIPPED.read_bytes())
    data[len(data) // 2] ^= 1
    copy.write_bytes(bytes(data))
    with pytest.raises(HoeError, match=r"not the shipped demo model .*git checkout .*--retrain"):
        shipped_model(copy, SHIPPED_SHA256)
    with pytest.raises(HoeError, match="is missing"):
        shipped_model(tmp_path / "absent.onnx", SHIPPED_SHA256)
    assert shipped_model(SHIPPED, SHIPPED_SHA256) == SHIPPED


def test_quick_retrain_path_trains_and_exports(tmp_path):
    """--quick: the --retrain path's model step (synthetic data, training, export) at toy size; the rest of the
    job is the shipped run's. A cached run is reused."""
    code = textwrap.dedent(f"""
        from pathlib import Path
        from demo.job import choose_model
        cache, absent = Path({str(tmp_path / "cache")!r}), Path({str(tmp_path / "absent.pth")!r})
        model, which, _ = choose_model(cache, False, True, absent, absent)
        print(model, model.stat().st_mtime_ns)
        print(which)
        again, _, _ = choose_model(cache, False, True, absent, absent)
        print(again.stat().st_mtime_ns)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.strip().splitlines()[-3:]
    (path, made), which, reused = lines[0].split(), lines[1], lines[2]
    assert Path(path) == tmp_path / "cache" / "tiny-synthetic-quick" / "model.onnx"
    assert "trained here on synthetic images" in which and "not real people" in which
    assert "(held-out synthetic images: MAE " in which  # the exported epoch's record, read back
    assert reused == made
    import onnxruntime as ort

    from runtime.engine.session import session_options  # this process may hold onnxruntime's global pool already

    sess = ort.InferenceSession(path, session_options(), providers=["CPUExecutionProvider"])
    assert [o.name for o in sess.get_outputs()] == ["orientation", "confidence"]


@pytest.mark.skipif(os.environ.get("PARTHOE_SLOW_TESTS") != "1",
                    reason="trains the full recipe (12 min on 2 idle cores); set PARTHOE_SLOW_TESTS=1")
def test_a_retrained_model_matches_the_shipped_accuracy(tmp_path):
    """The recipe run again from scratch lands within 1 degree of the shipped model's held-out MAE."""
    from demo.job import RECIPE, SHIPPED_HELD_OUT_MAE, exported_epoch_val, synthetic_model

    model = synthetic_model(tmp_path, RECIPE, tmp_path / "absent.pth")
    assert model.stat().st_size > 1_000_000
    mae = exported_epoch_val(model.parent / "run")["mae"]
    assert abs(mae - SHIPPED_HELD_OUT_MAE) <= 1.0, (mae, SHIPPED_HELD_OUT_MAE)


def test_the_demo_trains_with_the_readme_proof_command_line():
    """The demo calls the training function with a TrainConfig; it must be the one the README's synthetic-proof
    command line gives (plus --freeze none, which --init random implies), so the cached model is the same run."""
    from demo.job import RECIPE, train_config
    from export.train import parse_args

    readme = ("--data d/train --val d/val --out r --config tiny --init random --epochs 12 --lr 3e-3 "
              "--lr-schedule cosine --warmup-steps 100 --flip --crop-policy full --val-protocol full").split()
    assert train_config(RECIPE, Path("d"), Path("r")) == parse_args(readme + ["--freeze", "none"])
    assert RECIPE["version"] == "tiny-synthetic-v4"  # the cache key of the trained model: keep it while the
    # recipe is unchanged, so a cached model is reused


def test_python_m_demo_help():
    res = subprocess.run([sys.executable, "-m", "demo", "--help"], capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0 and res.stdout.startswith("usage: python -m demo")
    for option in ("--out", "--cache", "--retrain", "--quick"):
        assert option in res.stdout


def test_setup_refuses_an_unknown_profile():
    res = subprocess.run(["bash", str(REPO / "scripts" / "setup.sh"), "everything"], capture_output=True, text=True)
    assert res.returncode == 2 and "usage: bash scripts/setup.sh [all|demo|demo-train]" in res.stderr
