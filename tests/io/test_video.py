"""Frame sources, their error cases (with what OpenCV really does for each), the writers, the drawing."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from runtime.errors import HoeError
from runtime.io.draw import draw_frame, heading_vector
from runtime.io.sources import PrefetchSource, StreamBrokenError, open_source
from runtime.io.writers import AnnotatedVideoWriter, JsonLinesWriter, check_output_path, check_video_output_path
from runtime.types import Frame, FrameResult, PersonResult

from conftest import BACKGROUND, SMALL_VIDEO_FRAMES, small_video_box, small_video_frame


def read_all(src):
    with src:
        return list(src)


# ------------------------------------------------------------------------------------------ video files


def test_video_file_frames_indices_timestamps_and_content(small_video):
    src = open_source(video=small_video)
    assert src.info.fps == 10.0 and src.info.frame_count == SMALL_VIDEO_FRAMES
    assert (src.info.width, src.info.height) == (320, 240)
    frames = read_all(src)
    assert [f.index for f in frames] == list(range(SMALL_VIDEO_FRAMES))
    assert [f.time_s for f in frames] == pytest.approx([i / 10.0 for i in range(SMALL_VIDEO_FRAMES)])
    for f in frames:
        assert f.image.shape == (240, 320, 3) and f.image.dtype == np.uint8
        x1, y1, x2, y2 = (int(v) for v in small_video_box(f.index))
        # body colour (200, 180, 160) inside the box, background outside (mp4v is lossy: a tolerance)
        assert np.abs(f.image[y2 - 20, (x1 + x2) // 2].astype(int) - (200, 180, 160)).max() < 25
        assert np.abs(f.image[y2 - 20, min(x2 + 20, 319)].astype(int) - BACKGROUND).max() < 25


def test_prefetch_thread_gives_the_same_frames(small_video):
    plain = read_all(open_source(video=small_video))
    pre = read_all(open_source(video=small_video, prefetch=True, prefetch_depth=2))
    assert [f.index for f in pre] == [f.index for f in plain]
    assert all(np.array_equal(a.image, b.image) for a, b in zip(plain, pre))


def test_prefetch_stops_its_thread_when_closed_early(make_video, tmp_path):
    src = open_source(video=make_video(tmp_path / "v.mp4", 40), prefetch=True, prefetch_depth=2)
    it = iter(src)
    next(it)
    src.close()
    assert not src.source._thread.is_alive()


class FastSource:
    """A stand-in live source: 50 frames, 1 ms apart (a camera faster than its consumer)."""

    info = None

    def __iter__(self):
        import time

        for i in range(50):
            time.sleep(0.001)
            yield Frame(image=np.zeros((2, 2, 3), np.uint8), index=i, time_s=i * 0.001)

    def close(self):
        pass


def test_latest_only_reader_drops_stale_frames_for_a_slow_consumer():
    import time

    got = []
    src = PrefetchSource(FastSource(), latest_only=True)
    for f in src:
        got.append(f.index)
        time.sleep(0.01)  # ten times slower than the source
    src.close()
    assert got == sorted(set(got)) and got[-1] == 49  # in order, ends at the newest frame
    assert len(got) < 25  # most stale frames were dropped instead of queueing up (lag)
    # a file source through the same thread keeps every frame
    kept = [f.index for f in PrefetchSource(FastSource(), depth=2)]
    assert kept == list(range(50))


class StallingSource:
    """A camera whose driver read blocks without returning after three frames (a USB camera that stops
    sending): the read never ends, the device never closes."""

    def __init__(self):
        import threading

        self.info = type("Info", (), {"name": "camera 7"})()
        self.release = threading.Event()  # lets the blocked read end when the test is over

    def __iter__(self):
        for i in range(3):
            yield Frame(image=np.zeros((2, 2, 3), np.uint8), index=i, time_s=i * 0.1)
        self.release.wait()

    def close(self):
        pass


def test_a_stalled_camera_ends_with_the_broken_stream_error_after_the_timeout():
    import time

    src = StallingSource()
    reader = PrefetchSource(src, latest_only=False, stall_timeout_s=0.4)
    got = []
    t0 = time.monotonic()
    with pytest.raises(StreamBrokenError, match=r"camera 7 delivered no frame for 0.4 s .*frames 0-2 were processed") \
            as e:
        for f in reader:
            got.append(f.index)
    waited = time.monotonic() - t0
    src.release.set()
    reader.close()
    assert got == [0, 1, 2] and e.value.frame_index == 3
    assert 0.4 <= waited < 3.0  # bounded: the timeout, not for ever
    with pytest.raises(HoeError, match="stall timeout must be a positive"):
        PrefetchSource(src, stall_timeout_s=0)


def test_missing_directory_and_unreadable_paths(tmp_path):
    with pytest.raises(HoeError, match="video not found"):
        open_source(video=tmp_path / "nope.mp4")
    with pytest.raises(HoeError, match="is a directory"):
        open_source(video=tmp_path)
    with pytest.raises(HoeError, match="exactly one source"):
        open_source()
    with pytest.raises(HoeError, match="exactly one source"):
        open_source(video=tmp_path / "a.mp4", images=tmp_path)


def test_not_a_video_and_zero_byte_file(tmp_path):
    text = tmp_path / "notes.mp4"
    text.write_text("this is not a video\n" * 50)
    with pytest.raises(HoeError, match="not a video file"):  # OpenCV: VideoCapture does not open
        open_source(video=text)
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with pytest.raises(HoeError, match=r"empty \(0 bytes\)"):
        open_source(video=empty)


def test_empty_videos(tmp_path):
    # an .mp4 written with no frame: OpenCV refuses to open it -> the message names the MP4 container
    mp4 = tmp_path / "none.mp4"
    w = cv2.VideoWriter(str(mp4), cv2.VideoWriter_fourcc(*"mp4v"), 10, (320, 240))
    w.release()
    with pytest.raises(HoeError, match="MP4/MOV container.*no frames"):
        open_source(video=mp4)
    # an .avi with no frame opens and declares 0 frames
    avi = tmp_path / "none.avi"
    w = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 240))
    w.release()
    with pytest.raises(HoeError, match=r"empty video \(0 frames\)"):
        open_source(video=avi)


def test_truncated_avi_breaks_mid_way_after_the_good_frames(make_video, tmp_path):
    full = make_video(tmp_path / "full.avi", 20, fourcc="MJPG")
    data = full.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.5)])  # the header still declares 20 frames
    frames = []
    with pytest.raises(StreamBrokenError) as e:
        for f in open_source(video=cut):
            frames.append(f)
    k = len(frames)
    assert 0 < k < 20 and e.value.frame_index == k
    assert f"broke at frame {k} of 20" in str(e.value)
    # the frames before the break are the real ones, in order
    assert [f.index for f in frames] == list(range(k))
    ref = small_video_frame(k - 1)
    assert np.abs(frames[-1].image.astype(int) - ref.astype(int)).mean() < 10
    # same through the reader thread: frames first, then the error
    frames2 = []
    with pytest.raises(StreamBrokenError):
        for f in open_source(video=cut, prefetch=True):
            frames2.append(f)
    assert len(frames2) == k


def test_truncated_mp4_is_refused_at_open(small_video, tmp_path):
    """mp4v files carry their index (moov) at the end: a cut .mp4 does not open at all in OpenCV 5.1."""
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(small_video.read_bytes()[:3000])
    with pytest.raises(HoeError, match="truncated"):
        open_source(video=cut)


def test_missing_camera_is_a_hoe_error():
    with pytest.raises(HoeError, match="camera 97 could not be opened"):
        open_source(camera=97)


# ------------------------------------------------------------------------------------------ image folder


def test_image_folder_sorted_by_name_with_fps(tmp_path):
    for i in (2, 0, 1):
        cv2.imwrite(str(tmp_path / f"img_{i:03d}.png"), small_video_frame(i))
    (tmp_path / "notes.txt").write_text("ignored")
    src = open_source(images=tmp_path, fps=4.0)
    assert src.info.kind == "images" and src.info.frame_count == 3
    frames = read_all(src)
    assert [f.time_s for f in frames] == [0.0, 0.25, 0.5]
    for f in frames:  # png is lossless: exactly the written image, in name order
        assert np.array_equal(f.image, small_video_frame(f.index))


def test_image_folder_errors(tmp_path):
    with pytest.raises(HoeError, match="image folder not found"):
        open_source(images=tmp_path / "none")
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(HoeError, match="no images"):
        open_source(images=tmp_path)
    with pytest.raises(HoeError, match="is not a folder"):
        open_source(images=tmp_path / "a.txt")
    cv2.imwrite(str(tmp_path / "f0.png"), small_video_frame(0))
    cv2.imwrite(str(tmp_path / "f1.png"), small_video_frame(1))
    (tmp_path / "f2.png").write_bytes(b"not a png")
    cv2.imwrite(str(tmp_path / "f3.png"), small_video_frame(3))
    frames = []
    with pytest.raises(StreamBrokenError, match=r"f2\.png could not be read as an image \(frame 2\)") as e:
        for f in open_source(images=tmp_path):
            frames.append(f)
    assert len(frames) == 2 and e.value.frame_index == 2


def test_grey_images_become_bgr(tmp_path):
    cv2.imwrite(str(tmp_path / "g.png"), np.full((30, 40), 77, np.uint8))
    (f,) = read_all(open_source(images=tmp_path))
    assert f.image.shape == (30, 40, 3) and (f.image == 77).all()


# ------------------------------------------------------------------------------------------ writers


def _result(i, persons=()):
    return FrameResult(frame=i, time_s=i / 10, persons=list(persons))


def test_jsonl_lines_are_flushed_one_per_frame_with_nulls(tmp_path):
    path = tmp_path / "out.jsonl"
    w = JsonLinesWriter(path)
    w.write(None, _result(0))
    w.write(None, _result(1, [PersonResult(id=3, box=(1, 2, 3, 4), score=0.5, cut_by_edge=True,
                                     flags=["no_estimate_this_frame"])]))
    lines = path.read_text().splitlines()  # read before close: already on disk
    assert len(lines) == 2
    a, b = (json.loads(s) for s in lines)
    assert a == {"frame": 0, "time_s": 0.0, "persons": []}
    p = b["persons"][0]
    for key in ("deg", "deg_continuous", "confidence", "gated_deg", "smoothed_deg"):
        assert key in p and p[key] is None
    assert p["id"] == 3 and p["cut_by_edge"] is True and p["box"] == [1.0, 2.0, 3.0, 4.0]
    w.close()


def test_jsonl_to_stdout(capsys):
    w = JsonLinesWriter("-")
    w.write(None, _result(5))
    w.close()
    assert json.loads(capsys.readouterr().out) == {"frame": 5, "time_s": 0.5, "persons": []}


def test_jsonl_refuses_nan(tmp_path):
    w = JsonLinesWriter(tmp_path / "o.jsonl")
    with pytest.raises(ValueError):
        w.write(None, _result(0, [PersonResult(id=1, box=(0, 0, 1, 1), score=float("nan"), cut_by_edge=False)]))
    w.close()


def test_output_path_checks(tmp_path, small_video):
    with pytest.raises(HoeError, match="folder .* does not exist"):
        JsonLinesWriter(tmp_path / "no" / "o.jsonl")
    with pytest.raises(HoeError, match="is a directory"):
        JsonLinesWriter(tmp_path)
    with pytest.raises(HoeError, match="same file as the input"):
        check_output_path(small_video, "video output", (str(small_video),))
    assert check_output_path(tmp_path / "fine.jsonl", "JSON output") == tmp_path / "fine.jsonl"


@pytest.mark.parametrize("name, container", [("ann.mp4", b"ftypisom"), ("ann.m4v", b"ftypM4V "),
                                             ("ann.MOV", b"ftypqt  "), ("ann.mkv", b"\x1a\x45\xdf\xa3"),
                                             ("ann.avi", b"RIFF")])
def test_annotated_video_writer_roundtrip_and_resize(name, container, tmp_path):
    """Each name gets its container (the file's first bytes: the ISO ftyp box and its major brand, Matroska's
    EBML magic, RIFF) and every frame, the odd-sized one resized, not dropped; OpenCV decodes them all, in
    order (frame i is a flat grey of 40 i; mp4v is lossy: a tolerance)."""
    import av

    path = tmp_path / name
    w = AnnotatedVideoWriter(path, 10.0, (320, 240))
    for i in range(5):
        w.write_image(np.full((240, 320, 3), 40 * i, np.uint8))
    w.write_image(np.full((100, 100, 3), 220, np.uint8))  # another size: resized, not silently dropped
    w.close()
    assert w.frames_kept == 6
    cap = cv2.VideoCapture(str(path))
    means = []
    while (got := cap.read())[0]:
        means.append(got[1].mean())
    assert means == pytest.approx([0, 40, 80, 120, 160, 220], abs=8) and cap.get(cv2.CAP_PROP_FRAME_WIDTH) == 320
    head = path.read_bytes()[:12]
    assert container in (head[4:12], head[:4])
    with av.open(str(path)) as c:  # FFmpeg's demuxer: MPEG-4 Part 2
        assert c.streams.video[0].codec_context.name == "mpeg4"


def test_annotated_video_writer_errors(tmp_path):
    with pytest.raises(HoeError, match="does not exist"):
        AnnotatedVideoWriter(tmp_path / "no" / "a.mp4", 10, (320, 240))
    with pytest.raises(HoeError, match=r"cannot write video output .*a\.webm: name it \.mp4, \.m4v, \.mov, \.mkv"):
        AnnotatedVideoWriter(tmp_path / "a.webm", 10, (320, 240))
    assert not (tmp_path / "a.webm").exists()
    # the same check before any processing (hoe-infer runs it on its arguments)
    with pytest.raises(HoeError, match=r"a\.webm: name it"):
        check_video_output_path(tmp_path / "a.webm")
    assert check_video_output_path(tmp_path / "a.MKV") == tmp_path / "a.MKV"


# ------------------------------------------------------------------------------------------ drawing


@pytest.mark.parametrize("deg, vec", [(0, (0, -1)), (90, (-1, 0)), (180, (0, 1)), (270, (1, 0))])
def test_heading_vector_mebow_top_view(deg, vec):
    dx, dy = heading_vector(deg)
    assert (dx, dy) == pytest.approx(vec, abs=1e-12)


def _arrow_pixels(deg):
    """Draw one person with a known heading on black; return (image, dial centre guess)."""
    img = np.zeros((240, 320, 3), np.uint8)
    p = PersonResult(id=1, box=(140, 100, 200, 220), score=0.9, cut_by_edge=False, deg=deg, deg_continuous=deg,
                     confidence=0.8, gated_deg=deg, smoothed_deg=deg)
    out = draw_frame(img, _result(0, [p]))
    return img, out


@pytest.mark.parametrize("deg, side", [(180, "down"), (0, "up"), (90, "left"), (270, "right")])
def test_dial_arrow_points_the_mebow_way(deg, side):
    img, out = _arrow_pixels(deg)
    assert not img.any()  # the input is not drawn on
    # dial: radius = clamp(0.3 * 60, 12, 36) = 18, centre (170, 100 - 18 - 4 = 78)
    cx, cy, r = 170, 78, 18
    probe = {"down": (cx, cy + r // 2), "up": (cx, cy - r // 2), "left": (cx - r // 2, cy),
             "right": (cx + r // 2, cy)}
    for name, (x, y) in probe.items():
        lit = out[y, x].astype(int).sum() > 150
        assert lit == (name == side), f"{deg} deg: pixel {name} of the dial lit={lit}"


def test_untrained_banner_only_for_random_init():
    img = np.zeros((240, 320, 3), np.uint8)
    untrained = draw_frame(img, _result(0), untrained=True)
    trained = draw_frame(img, _result(0), untrained=False)
    assert (untrained[-3, 300] == (0, 0, 255)).all()  # red banner at the bottom
    assert not trained[-3].any()
