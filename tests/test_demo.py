"""The README's main job end to end at toy size: synthetic training, export, hoe-infer, scoring."""
import json

import cv2

from export import demo


def test_quick_demo_writes_video_json_and_score(tmp_path, monkeypatch):
    monkeypatch.setattr(demo, "OFFICIAL", tmp_path / "models" / "parthoe_s.pth")  # absent: synthetic path
    monkeypatch.setattr(demo, "YOLOX", tmp_path / "models" / "yolox_nano.onnx")
    out = tmp_path / "out"
    assert demo.main(["--quick", "--out", str(out), "--cache", str(tmp_path / "cache")]) == 0
    gt = json.loads((out / "clip" / "gt.json").read_text())["frames"]
    lines = (out / "results.jsonl").read_text().splitlines()
    assert len(lines) == len(gt) > 100
    visible = [g for g in gt if g["box"] is not None]
    with_person = [json.loads(l) for l in lines if json.loads(l)["persons"]]
    assert len(with_person) == len(visible)  # the clip's own boxes drive the tracker
    cap = cv2.VideoCapture(str(out / "annotated.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(gt)
    cap.release()
    score = json.loads((out / "score.json").read_text())
    assert "trained on synthetic images" in score["model"]
    assert score["metrics"]["smoothed_deg"]["n"] == len(visible)
    assert (tmp_path / "cache" / "tiny-synthetic-quick" / "model.onnx").exists()
