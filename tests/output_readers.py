"""The four outputs read back with real readers, for tests/test_survival.py and tests/survival_sweep.py.

- JSON lines: ``json.loads`` per line, frames 0, 1, 2, ... without a gap, the file ending on a newline.
- Video: ``cv2.VideoCapture`` decodes every frame; for MP4, M4V and MOV also a container check written from
  ISO/IEC 14496-12: the top-level boxes tile the file exactly, ``ftyp`` then ``moov``, every ``moof`` is
  followed by its ``mdat``, and the ``trun`` sample counts add up to the frames OpenCV decoded.
- ROS 2 bag: rosbags' ``AnyReader`` (metadata.yaml and the MCAP file), messages per topic.
- MCAP: the mcap library's reader (``mcap.reader.make_reader``), messages per topic, and tests/mcap_spec.py's
  reader written from the specification.
"""
from __future__ import annotations

import json
import struct
from pathlib import Path


def json_frames(path) -> int:
    text = Path(path).read_text()
    assert text == "" or text.endswith("\n"), "the file ends inside a line"
    frames = [json.loads(x)["frame"] for x in text.splitlines()]
    assert frames == list(range(len(frames)))
    return len(frames)


def _boxes(data: bytes, start: int = 0, end: int | None = None):
    pos, end = start, len(data) if end is None else end
    while pos < end:
        assert pos + 8 <= end, f"a box header cut at {pos}"
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        head = 8
        if size == 1:
            size, head = struct.unpack(">Q", data[pos + 8:pos + 16])[0], 16
        assert size >= head and pos + size <= end, f"box {kind!r} at {pos} runs past the end ({size} bytes)"
        yield kind, pos + head, pos + size
        pos += size


def mp4_container(path) -> dict:
    """Top-level box check of a fragmented MP4; returns brand, fragments and the samples the trun boxes count."""
    data = Path(path).read_bytes()
    top = list(_boxes(data))
    kinds = [k for k, _, _ in top]
    assert kinds[:2] == [b"ftyp", b"moov"], kinds[:4]
    samples = fragments = 0
    for j, (kind, a, b) in enumerate(top):
        if kind == b"moof":
            assert j + 1 < len(top) and top[j + 1][0] == b"mdat", "a fragment header without its data"
            fragments += 1
            for k2, a2, b2 in _boxes(data, a, b):
                if k2 == b"traf":
                    for k3, a3, _ in _boxes(data, a2, b2):
                        if k3 == b"trun":
                            samples += struct.unpack(">I", data[a3 + 4:a3 + 8])[0]
    return {"brand": data[8:12].decode(), "fragments": fragments, "samples": samples, "boxes": len(top)}


# the major brand (ftyp) each ISO base media name gets: ISO/IEC 14496-14's isom, Apple's M4V and QuickTime's qt
ISO_BRANDS = {".mp4": "isom", ".m4v": "M4V ", ".mov": "qt  "}


def video_frames(path) -> int:
    """Frames cv2.VideoCapture decodes; for an MP4, M4V or MOV name, asserts the container check agrees."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"OpenCV cannot open {path}"
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    brand = ISO_BRANDS.get(Path(path).suffix.lower())
    if brand is not None:
        box = mp4_container(path)
        assert box["samples"] == n and box["brand"] == brand, (box, n)
    return n


def bag_counts(path) -> dict[str, int]:
    from rosbags.highlevel import AnyReader

    out: dict[str, int] = {}
    with AnyReader([Path(path)]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            out[conn.topic] = out.get(conn.topic, 0) + 1
    return out


def mcap_counts(path) -> dict[str, int]:
    from mcap.reader import make_reader

    from mcap_spec import read_mcap

    out: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            out[channel.topic] = out.get(channel.topic, 0) + 1
    spec = read_mcap(Path(path))
    assert {t: len(spec.topic_messages(t)) for t in out} == out
    return out
