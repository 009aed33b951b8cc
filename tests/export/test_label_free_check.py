"""The label-free fidelity check (export/fidelity.py ``label_free`` / ``LabelFreeTolerance``, export/footage.py,
export/variant_check.py) and the guard against drift: variants of the trained demo model checked on a generated
video with its boxes, and ``--device auto`` choosing among the ones that passed, on this CPU class only.

References: hand-computed changes and pair counts, a pair-by-pair loop for the confidence order, the renderer's
own boxes for the generated video, and the verdicts as the ``onnx`` library reads them back from the files."""
from __future__ import annotations

import json
import shutil

import numpy as np
import onnx
import pytest
from test_fidelity import outputs  # one-hot rows at given bins (they decode exactly to 5 * bin)

from export.fidelity import LabelFreeTolerance, compare, discordant_pairs, label_free
from export.footage import BLOCK_FRAMES, Footage, footage_crops
from runtime.errors import HoeError

from conftest import REPO, SMALL_VIDEO_FRAMES, small_video_box, small_video_frame, write_video

DEMO = REPO / "models" / "demo_tiny.onnx"


def test_label_free_figures_hand_computed():
    ref = outputs([0, 10, 20, 30], [0.9, 0.8, 0.7, 0.6])  # 0, 50, 100, 150 deg
    var = outputs([0, 11, 20, 66], [0.9, 0.7, 0.75, 0.6])  # 0, 55, 100, 330 deg: the last one flipped (180)
    lf = label_free(ref, var)
    assert lf["n"] == 4 and lf["flip_rate"] == pytest.approx(0.25)
    assert lf["continuous_mean_deg"] == pytest.approx((0 + 5 + 0 + 180) / 4)
    assert lf["official_mean_deg"] == pytest.approx((0 + 5 + 0 + 180) / 4)
    assert lf["conf_change_mean"] == pytest.approx((0 + 0.1 + 0.05 + 0) / 4)
    assert lf["conf_change_max"] == pytest.approx(0.1)
    # fp32 orders all 6 pairs (every gap >= 0.1); the variant reverses one: (0.8, 0.7) -> (0.7, 0.75)
    assert lf["conf_discordant"] == pytest.approx(1 / 6)
    ok, failed = LabelFreeTolerance().check({"label_free": lf})
    assert not ok and len(failed) == 3  # heading 46 deg, 25 % flips, 17 % of pairs
    same = compare(ref, outputs([0, 10, 20, 30], [0.9, 0.8, 0.7, 0.6]))
    assert LabelFreeTolerance().check(same) == (True, [])


def test_discordant_pairs_against_a_pair_loop_and_the_margin():
    rng = np.random.default_rng(4)
    a = rng.uniform(0.4, 0.9, 60)
    b = a + rng.normal(0, 0.01, 60)
    for margin in (0.0, 0.01, 0.05):
        pairs = [(i, j) for i in range(60) for j in range(i + 1, 60) if abs(a[i] - a[j]) >= margin and a[i] != a[j]]
        want = np.mean([np.sign(a[i] - a[j]) != np.sign(b[i] - b[j]) for i, j in pairs])
        assert discordant_pairs(a, b, margin) == pytest.approx(want)
    # a nearly tied pair in fp32 (0.5 vs 0.505) is no ranking the variant could break
    assert discordant_pairs(np.array([0.5, 0.505, 0.9]), np.array([0.505, 0.5, 0.9])) == 0.0


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """The generated demo clip (a walking, turning figure) with the renderer's boxes, at 5 FPS (60 frames)."""
    from export.synthetic.video import render_video

    folder = tmp_path_factory.mktemp("clip")
    video = render_video(folder, seed=0, fps=5.0, hw=(240, 320))
    return video, folder / "boxes.jsonl"


def test_footage_crops_split_calibration_and_check_frames(clip):
    video, boxes = clip
    crops0, text0 = footage_crops(Footage(video=video, boxes=boxes), 40, part=0)
    crops1, _ = footage_crops(Footage(video=video, boxes=boxes), 40, part=1)
    assert crops0.shape[1:] == (3, 256, 192) and crops0.dtype == np.float32 and "even 25-frame blocks" in text0
    assert len(crops0) > 5 and len(crops1) > 5 and not any(np.array_equal(crops0[0], c) for c in crops1)
    with_person = [json.loads(t)["frame"] for t in boxes.read_text().splitlines() if json.loads(t)["boxes"]]
    assert len(footage_crops(Footage(video=video, boxes=boxes), 1000)[0]) == len(with_person)
    assert BLOCK_FRAMES == 25


def test_bad_footage_is_one_line_each(tmp_path, clip):
    video, _ = clip
    small = write_video(tmp_path / "s.mp4", (small_video_frame(i) for i in range(SMALL_VIDEO_FRAMES)))
    (tmp_path / "none.jsonl").write_text("".join(json.dumps({"frame": i, "boxes": []}) + "\n" for i in range(20)))
    with pytest.raises(HoeError, match="no person in .*s.mp4"):
        footage_crops(Footage(video=small, boxes=tmp_path / "none.jsonl"), 10)
    late = tmp_path / "late.jsonl"  # boxes for 60 frames of another video, on a 20-frame one
    late.write_text("".join(json.dumps({"frame": i, "boxes": [[*small_video_box(i % 20), 0.9]]}) + "\n"
                            for i in range(60)))
    with pytest.raises(HoeError, match="boxes up to frame 59, but .*s.mp4 has 20 frames"):
        footage_crops(Footage(video=small, boxes=late), 10)
    far = tmp_path / "far.jsonl"  # boxes of a 1280x720 video on 320x240 frames
    far.write_text(json.dumps({"frame": 3, "boxes": [[900, 300, 980, 600]]}) + "\n")
    with pytest.raises(HoeError, match="outside the 320x240 frames"):
        footage_crops(Footage(video=small, boxes=far), 10)
    with pytest.raises(HoeError, match="boxes .* or a person detector"):
        Footage(video=small)


def _props(path):
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


def test_drift_guard_auto_takes_the_fastest_passing_variant_of_this_cpu_class(tmp_path, clip):
    """The trained demo model's int8 variants, checked on the generated clip; auto may run only those that
    passed here, and never one whose pass was made on another CPU class."""
    from export.quantize import quantize_int8
    from export.variant_check import FidelityCheck
    from runtime.engine import auto
    from runtime.engine.isa import CLASSES, host_cpu

    video, boxes = clip
    fp32 = shutil.copyfile(DEMO, tmp_path / "m.onnx")
    files = [quantize_int8(fp32, tmp_path / "m.int8.onnx"),
             quantize_int8(fp32, tmp_path / "m.int8r.onnx", reduce_range=True)]
    other = shutil.copyfile(files[1], tmp_path / "m.int8x.onnx")  # the same bytes, judged elsewhere (below)
    images, on = footage_crops(Footage(video=video, boxes=boxes), 60, part=1)
    check = FidelityCheck(fp32, images, "cpu", on=on)
    lines = [line for f in files for line in check.judge(f)]
    cls = host_cpu().isa_class
    verdicts = {f.name: _props(f)["fidelity"] for f in files}
    for f, line in zip(files, lines):
        assert verdicts[f.name] == f"cpu@{cls}=" + ("pass" if "WITHIN tolerance" in line else "fail")
        figures = json.loads(_props(f)["fidelity_figures"])[f"cpu@{cls}"]
        assert figures["rule"] == "label-free" and figures["n"] == len(images) and "synthetic_demo.mp4" in figures["on"]
    passed = {f.name for f in files if verdicts[f.name].endswith("=pass")}
    assert passed, lines  # the trained model's int8 files stay within tolerance on its own kind of footage
    elsewhere = next(c for c in CLASSES if c != cls)
    from export.fidelity import record_verdict
    record_verdict(other, f"cpu@{elsewhere}", True)  # hand-set: a pass made on another CPU class
    cands, left = auto.candidates(fp32, ["cpu"], cls)
    assert {c.path.name for c in cands} == {"m.onnx"} | passed
    assert any(t.startswith("m.int8x.onnx on cpu (no fidelity verdict)") for t in left), left
    choice = auto.resolve(fp32, lambda p, d: __import__("runtime.engine.session", fromlist=["x"]).make_session(p, d),
                          have_openvino=False, have_cuda=False, cache=auto.ProbeCache(tmp_path / "cache"), probe=True)
    fastest = min((auto.score(t), k) for k, t in choice.times.items())[1]
    assert f"{choice.path.name} on {choice.device}" == fastest
    assert set(choice.times) == {f"{n} on cpu" for n in {"m.onnx"} | passed}  # only faithful files were probed


def test_to_onnx_check_video_records_label_free_verdicts_and_refuses_bad_input(tmp_path, clip, capsys):
    from export import to_onnx
    from runtime.engine.isa import host_cpu

    video, boxes = clip
    out = tmp_path / "m.onnx"
    rc = to_onnx.main(["--random-init", "--config", "tiny", "--int8", "--output", str(out), "--check-video",
                       str(video), "--check-boxes", str(boxes), "--check-limit", "40"])
    text = capsys.readouterr().out
    line = next(t for t in text.splitlines() if t.startswith("fidelity of m.int8.onnx on cpu"))
    assert "person crops of synthetic_demo.mp4" in line and "flips" in line
    verdict = "pass" if "WITHIN tolerance" in line else "fail"
    assert rc == (0 if verdict == "pass" else 4)
    assert _props(tmp_path / "m.int8.onnx")["fidelity"] == f"cpu@{host_cpu().isa_class}={verdict}"

    def refused(args, want):
        rc = to_onnx.main(args)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 1 and len(err) == 1 and err[0].startswith("error: ") and want in err[0], err

    empty = tmp_path / "empty.jsonl"
    n = len(boxes.read_text().splitlines())  # the clip's frames
    empty.write_text("".join(json.dumps({"frame": i, "boxes": []}) + "\n" for i in range(n)))
    fresh = tmp_path / "fresh" / "n.onnx"
    refused(["--random-init", "--config", "tiny", "--int8", "--output", str(fresh), "--check-video", str(video),
             "--check-boxes", str(empty)], "no person in")
    late = tmp_path / "late.jsonl"
    late.write_text(json.dumps({"frame": 500, "boxes": [[10, 10, 60, 200]]}) + "\n")
    refused(["--random-init", "--config", "tiny", "--int8", "--output", str(fresh), "--check-video", str(video),
             "--check-boxes", str(late)], "made for other footage")
    assert not fresh.exists() and not fresh.with_name("n.int8.onnx").exists()  # nothing written
    # --check-only on a family holding a variant of another model: refused, and no verdict is written
    stranger = tmp_path / "m.int8r.onnx"
    shutil.copyfile(DEMO, stranger)  # another model's weights, named as m's variant
    before = {p.name: p.read_bytes() for p in tmp_path.glob("m*.onnx")}
    refused(["--check-only", "--output", str(out), "--check-video", str(video), "--check-boxes", str(boxes)],
            "m.int8r.onnx is a variant of another model")
    assert {p.name: p.read_bytes() for p in tmp_path.glob("m*.onnx")} == before


def test_footage_from_an_image_folder(tmp_path):
    import cv2

    from conftest import write_small_video_boxes

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(SMALL_VIDEO_FRAMES):
        cv2.imwrite(str(folder / f"{i:04d}.png"), small_video_frame(i))
    boxes = write_small_video_boxes(tmp_path / "b.jsonl", SMALL_VIDEO_FRAMES)
    crops, text = footage_crops(Footage(images=folder, boxes=boxes), 100)
    assert len(crops) == SMALL_VIDEO_FRAMES and "frames" in text  # one box a frame, every frame
    with pytest.raises(HoeError, match="no person in .*frames in the frames kept for this step"):
        footage_crops(Footage(images=folder, boxes=boxes), 100, part=1)  # 20 frames: all in the first block


def test_footage_people_from_a_detector(tmp_path):
    """--detector finds the people: a YOLOX stand-in that reports the small video's box crops every frame; one
    that reports nobody is footage with no person (one line)."""
    from yolox_stub import build_yolox_stub

    small = write_video(tmp_path / "s.mp4", (small_video_frame(i) for i in range(SMALL_VIDEO_FRAMES)))
    seen = build_yolox_stub(tmp_path / "det.onnx", 416, persons=[(100, 50, 180, 230, 0.9)], frame_hw=(240, 320))
    crops, text = footage_crops(Footage(video=small, detector=seen), 100)
    assert len(crops) == SMALL_VIDEO_FRAMES and "s.mp4" in text  # one person a frame
    blind = build_yolox_stub(tmp_path / "blind.onnx", 416, persons=[])
    with pytest.raises(HoeError, match="no person in .*s.mp4: the detector blind.onnx found none"):
        footage_crops(Footage(video=small, detector=blind), 100)
