"""Run as a script by tests/test_survival.py: one writer, a disk that fills up at many points.

    python tests/survival_sweep.py KIND OUTDIR N   (KIND: json, video, bag, mcap; video.mkv, video.avi, ...: the
                                                    video in the container that suffix names, video: .mp4)

First a run without a limit gives the file's full size S; then for limits from a few bytes (the header
fails) through fractions of S to S - 5 (only the closing index fails), RLIMIT_FSIZE's soft limit is set to
it (the kernel then refuses writes past that size with EFBIG, as a full disk would; Python ignores SIGXFSZ),
N noisy frames are written until the writer raises, the writer is closed, the limit is lifted again (a soft
limit may go back up to the hard one), and the file is read back with the real readers
(tests/output_readers.py). One JSON line per limit on stdout.
"""
from __future__ import annotations

import json
import os
import resource
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runtime.errors import HoeError  # noqa: E402
from runtime.types import Frame  # noqa: E402

from output_readers import bag_counts, json_frames, mcap_counts, video_frames  # noqa: E402
from robot_results import image_only  # noqa: E402

HARD = resource.getrlimit(resource.RLIMIT_FSIZE)[1]


def open_writer(kind: str, path: Path):
    if kind == "json":
        from runtime.io.writers import JsonLinesWriter
        return JsonLinesWriter(path)
    if kind.startswith("video"):
        from runtime.io.writers import AnnotatedVideoWriter
        return AnnotatedVideoWriter(path, 10.0, (160, 120))
    if kind == "bag":
        from runtime.ros.bag_writer import BagWriter
        return BagWriter(path, images=True)
    from runtime.ros.foxglove import FoxgloveWriter
    return FoxgloveWriter(mcap_path=path)


def read_back(kind: str, path: Path) -> int:
    if kind == "json":
        return json_frames(path)
    if kind.startswith("video"):
        return video_frames(path)
    if kind == "bag":
        return bag_counts(path).get("/hoe/detections", 0)
    return mcap_counts(path).get("/hoe/annotations", 0)


def run(kind: str, path: Path, n: int, limit: int | None) -> dict:
    rng = np.random.default_rng(1)
    frames = [Frame(image=rng.integers(0, 256, (120, 160, 3), dtype=np.uint8), index=i, time_s=i / 10)
              for i in range(n)]
    ok, err, writer = 0, None, None
    if limit is not None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, HARD))
    try:
        writer = open_writer(kind, path)
        for i in range(n):
            writer.write(frames[i], image_only(i))
            ok += 1
    except HoeError as e:
        err = str(e)
    finally:
        if writer is not None:
            try:
                writer.close()
            except HoeError as e:
                err = err or str(e)
        resource.setrlimit(resource.RLIMIT_FSIZE, (HARD, HARD))
    out = {"limit": limit, "ok": ok, "error": err, "opened": writer is not None,
           "kept": getattr(writer, "frames_kept", None)}
    try:
        out["read"] = read_back(kind, path)
    except Exception as e:  # noqa: BLE001 (reported to the test, which decides)
        out["read"], out["read_error"] = None, f"{type(e).__name__}: {e}"
    return out


def main() -> None:
    kind, outdir, n = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
    suffix = {"json": ".jsonl", "video": ".mp4", "bag": "", "mcap": ".mcap"}.get(kind, kind[len("video"):])
    full = run(kind, outdir / f"full{suffix}", n, None)
    size = sum(f.stat().st_size for f in (outdir / f"full{suffix}").rglob("*")) if kind == "bag" else \
        os.path.getsize(outdir / f"full{suffix}")
    if kind == "bag":  # the limit is per file: the MCAP file inside the folder is what grows
        size = max(f.stat().st_size for f in (outdir / "full").glob("*.mcap"))
    full["size"] = size
    print(json.dumps(full), flush=True)
    limits = sorted({60, 400, *(int(size * f) for f in (0.05, 0.2, 0.4, 0.6, 0.8, 0.95)), size - 40, size - 5})
    for j, limit in enumerate(limits):
        print(json.dumps(run(kind, outdir / f"cut{j}{suffix}", n, limit)), flush=True)


if __name__ == "__main__":
    main()
