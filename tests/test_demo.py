"""The README's main job end to end at toy size: synthetic training, export, hoe-infer, scoring.

Run in a subprocess: hoe-infer creates onnxruntime's process-wide thread pool, which must not leak into the
pytest process (plain onnxruntime sessions made by later tests would then be refused)."""
import json
import subprocess
import sys
import textwrap

import cv2


def test_quick_demo_writes_video_json_and_score(tmp_path):
    out, cache, models = tmp_path / "out", tmp_path / "cache", tmp_path / "models"
    code = textwrap.dedent(f"""
        from pathlib import Path
        from export import demo
        demo.OFFICIAL = Path({str(models / "parthoe_s.pth")!r})   # absent: the synthetic path
        demo.YOLOX = Path({str(models / "yolox_nano.onnx")!r})
        raise SystemExit(demo.main(["--quick", "--out", {str(out)!r}, "--cache", {str(cache)!r}]))
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    gt = json.loads((out / "clip" / "gt.json").read_text())["frames"]
    lines = (out / "results.jsonl").read_text().splitlines()
    assert len(lines) == len(gt) > 100
    visible = [g for g in gt if g["box"] is not None]
    with_person = [json.loads(line) for line in lines if json.loads(line)["persons"]]
    assert len(with_person) == len(visible)  # the clip's own boxes drive the tracker
    cap = cv2.VideoCapture(str(out / "annotated.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(gt)
    cap.release()
    score = json.loads((out / "score.json").read_text())
    assert "trained on synthetic images" in score["model"]
    assert score["metrics"]["smoothed_deg"]["n"] == len(visible)
    assert (cache / "tiny-synthetic-quick" / "model.onnx").exists()
    assert "model used:" in res.stderr
