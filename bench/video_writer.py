"""The annotated video's writer: milliseconds a frame, bytes, and what OpenCV reads back, per container.

    python -m bench.video_writer [--video CLIP] [--frames 200] [--reps 3] [--baseline-tree DIR] [--json OUT]

Frames: the first ``--frames`` frames of CLIP, decoded once into memory (default: the demo's synthetic clip,
rendered at the demo's size, 480 x 360 at 15 fps, by export.synthetic.render_video). Each variant writes them
all twice in a process of its own (an untimed pass first, so libraries are loaded and caches warm, as in a
long run), the variants interleaved rep by rep (1, 2, ..., 1, 2, ...) so a change in the machine's load
touches every variant alike. Figures, medians over the reps: ``ms a frame``, the wall time of the second
pass's frame writes divided by the frames; ``CPU ms a frame``, the process's CPU time over those writes (all
its threads: the old writer copied the stream on a second one) divided by the frames, the fairer figure on a
busy machine; ``first open + close ms``, the first pass's wall time outside the frame writes (loading the
libraries: ``import av`` is about 70 ms):

- ``.mp4``, ``.mov``, ``.mkv``, ``.avi``: runtime.io.writers.AnnotatedVideoWriter of this tree (PyAV) writing
  that name, ``write_image`` per frame (the drawing is not timed: it is the same for every writer);
- ``opencv plain .mp4``: ``cv2.VideoWriter`` writing a plain (not fragmented) MP4 itself with the same codec
  (mp4v), unchecked: what a writer costs that keeps nothing when the run is cut;
- ``baseline .mp4``: with ``--baseline-tree DIR``, the AnnotatedVideoWriter of the tree in DIR (another
  revision, e.g. ``git worktree add /tmp/old <commit>``), run with DIR first on the Python path.

Per variant also: the file's bytes and bytes a frame, the frames cv2.VideoCapture decodes from it and their
mean PSNR against the input frames (dB). The table ends with the CPU, its ISA and the load average before and
after. Timings belong under the timing lock on a shared machine (``flock -x /tmp/timing.lock ...``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from runtime.errors import CommandParser, HoeError, guarded_main

REPO = Path(__file__).resolve().parents[1]
OURS = (".mp4", ".mov", ".mkv", ".avi")


def load_frames(video: Path, n: int) -> tuple[np.ndarray, float]:
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise HoeError(f"cannot open {video}")
    fps = cap.get(cv2.CAP_PROP_FPS) or 10.0
    frames = []
    while len(frames) < n:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    if not frames:
        raise HoeError(f"{video} has no frame")
    return np.stack(frames), fps


def write_once(variant: str, frames: np.ndarray, fps: float, out: Path) -> tuple[float, float, float]:
    """Write every frame with ``variant``: seconds of the frames' writes (wall, CPU), of opening and closing."""
    h, w = frames.shape[1:3]
    t0 = time.perf_counter()
    if variant == "opencv":
        vw = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        write, close = vw.write, vw.release
    else:
        from runtime.io.writers import AnnotatedVideoWriter

        aw = AnnotatedVideoWriter(out, fps, (w, h))
        write, close = aw.write_image, aw.close
    t1, c1 = time.perf_counter(), time.process_time()  # every thread's CPU time
    for f in frames:
        write(f)
    t2, c2 = time.perf_counter(), time.process_time()
    close()
    return t2 - t1, c2 - c1, (t1 - t0) + (time.perf_counter() - t2)


def read_back(path: Path, frames: np.ndarray) -> tuple[int, float]:
    """Frames cv2.VideoCapture decodes from ``path`` and their mean PSNR against ``frames`` (dB)."""
    cap = cv2.VideoCapture(str(path))
    n, psnr = 0, []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        if n < len(frames) and f.shape == frames[n].shape:
            mse = float(np.mean((f.astype(np.float64) - frames[n]) ** 2))
            psnr.append(10 * np.log10(255.0 ** 2 / max(mse, 1e-12)))
        n += 1
    cap.release()
    return n, float(np.mean(psnr)) if psnr else float("nan")


def has_fma() -> bool:
    try:
        return " fma " in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


def worker(args) -> int:
    """One variant, one rep (a child process): prints a JSON line."""
    frames = np.load(args.frames_file)
    out = Path(args.out)
    _, _, open_close = write_once(args.variant, frames, args.fps, out.with_name("warm" + out.suffix))
    seconds, cpu, _ = write_once(args.variant, frames, args.fps, out)
    n, psnr = read_back(out, frames)
    print(json.dumps({"s": seconds, "cpu_s": cpu, "open_close_s": open_close, "bytes": out.stat().st_size, "read": n,
                      "psnr": psnr}))
    return 0


def variants(baseline: Path | None) -> list[tuple[str, str, str, Path | None]]:
    """(name, worker variant, file suffix, tree first on the Python path)."""
    rows = [(s, "ours", s, None) for s in OURS] + [("opencv plain .mp4", "opencv", ".mp4", None)]
    if baseline is not None:
        rows.append(("baseline .mp4", "ours", ".mp4", baseline))
    return rows


def main(argv=None) -> int:
    p = CommandParser(prog="python -m bench.video_writer", description=__doc__.split("\n")[0])
    p.add_argument("--video", type=Path, help="clip whose frames are written (default: the demo's synthetic clip)")
    p.add_argument("--frames", type=int, default=200, help="frames written per run (default 200)")
    p.add_argument("--reps", type=int, default=3, help="runs per variant, interleaved (default 3)")
    p.add_argument("--baseline-tree", type=Path, help="also time the AnnotatedVideoWriter of the tree in this folder")
    p.add_argument("--json", type=Path, help="write the figures here too")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--variant", help=argparse.SUPPRESS)
    p.add_argument("--frames-file", help=argparse.SUPPRESS)
    p.add_argument("--fps", type=float, help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args)
    from bench.latency.machine import loadavg, machine_info

    with tempfile.TemporaryDirectory(prefix="hoe-video-bench-") as tmp:
        tmp = Path(tmp)
        video = args.video
        if video is None:
            from export.synthetic.video import render_video

            video = render_video(tmp / "clip")
        frames, fps = load_frames(video, args.frames)
        np.save(tmp / "frames.npy", frames)
        rows = variants(args.baseline_tree)
        runs: dict[str, list[dict]] = {name: [] for name, *_ in rows}
        load0 = loadavg()
        for _ in range(args.reps):
            for name, variant, suffix, tree in rows:
                env = dict(os.environ, OMP_NUM_THREADS="1", OPENCV_LOG_LEVEL="ERROR",
                           PYTHONPATH=os.pathsep.join([str(tree or REPO), str(REPO)]))
                out = tmp / f"v{suffix}"
                out.unlink(missing_ok=True)
                proc = subprocess.run([sys.executable, "-m", "bench.video_writer", "--worker", "--variant", variant,
                                       "--frames-file", str(tmp / "frames.npy"), "--fps", str(fps), "--out", str(out)],
                                      cwd=tree or REPO, env=env, capture_output=True, text=True, timeout=600)
                if proc.returncode != 0:
                    raise HoeError(f"{name} failed: {proc.stderr.strip()[-500:]}")
                runs[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
        load1 = loadavg()
    n, (h, w) = len(frames), frames.shape[1:3]
    info = machine_info()
    print(f"{n} frames of {w} x {h} ({video.name}), {args.reps} reps, medians")
    print("| writer | ms a frame | CPU ms a frame | first open + close ms | bytes | bytes a frame | frames read back | "
          "PSNR (dB) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    table = {}
    for name, runs_ in runs.items():
        ms = statistics.median(r["s"] for r in runs_) * 1e3 / n
        oc = statistics.median(r["open_close_s"] for r in runs_) * 1e3
        cpu = statistics.median(r["cpu_s"] for r in runs_) * 1e3 / n
        r = runs_[-1]
        table[name] = {"ms_per_frame": round(ms, 3), "ms_all": [round(x["s"] * 1e3 / n, 3) for x in runs_],
                       "cpu_ms_per_frame": round(cpu, 3), "open_close_ms": round(oc, 1), "bytes": r["bytes"],
                       "read": r["read"], "psnr": round(r["psnr"], 2)}
        print(f"| {name} | {ms:.2f} | {cpu:.2f} | {oc:.0f} | {r['bytes']:,} | {r['bytes'] / n:,.0f} | {r['read']} | "
              f"{r['psnr']:.2f} |")
    isa = sorted({*(info.get("isa") or []), *(["fma"] if has_fma() else [])})
    print(f"CPU {info.get('cpu')} ({', '.join(isa)}), {os.cpu_count()} CPUs; "
          f"load average {load0[0]:.1f} -> {load1[0]:.1f}; {time.strftime('%Y-%m-%d')}")
    if args.json:
        args.json.write_text(json.dumps({"frames": n, "size": [w, h], "video": video.name, "table": table,
                                         "cpu": info.get("cpu"), "isa": isa,
                                         "load": [load0, load1]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(guarded_main(main))
