"""hoe-batch against a plain loop of hoe-infer over the same files, and what Ray adds per file.

    python -m bench.batch_throughput [--files 8] [--frames 150] [--model models/demo_tiny.onnx] [--work DIR]

The material: ``--files`` copies of one generated clip (export/synthetic/video.py's demo clip at 768 x 576,
cut to ``--frames`` frames) and bench/detector_standins.py's YOLOX stand-in (its network costs nothing, its
five persons a frame cost the crops, the tracker and the HOE model: the shipped demo_tiny.onnx). Measured,
each as the command a user runs (a new process, wall clock):

1. ``loop``: ``for f in files: hoe-infer --video f ...`` (hoe-infer's default threads: one per core);
2. ``batch 1x2``: hoe-batch on a local Ray runtime of 2 CPUs, 2 CPUs per task: one task at a time, 2 threads;
3. ``batch 2x1``: the same runtime, 1 CPU per task: two tasks at once, 1 thread each;
4. ``batch 2x1 --address``: the same tasks on a head of 2 CPUs started beforehand with ``ray start --head``
   (joining a running cluster: no runtime start in the batch's time), its workers at nice 0 as in 2. and 3.
   (``RAY_worker_niceness=0``; Ray's default, 15, would let every other process on a shared machine go first).

For each: wall seconds, frames per second over all files, and for the batches the time Ray adds per file:
``(wall - sum(task seconds) / tasks at once) / files``, where a task's seconds (the manifest's ``time_s``) are
hoe-infer's own work on its worker, loading the model included; what is left is the driver's start, Ray's start
and stop, worker processes' start, scheduling and result transfer, spread over the files. Then Ray's parts
alone, in this process: ``ray.init`` + ``ray.shutdown`` of a local runtime, and the round trip of a no-op task
(submit to result, 200 in a row). The goal (issue 37): the added time under 5 % of a 30 s file (1.5 s), and
``batch 2x1`` at least the loop's speed.

Run it under the timing lock (``flock -x /tmp/timing.lock python -m bench.batch_throughput``); the CPU, its ISA
and the load are printed with the table.
"""
from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

from runtime.errors import CommandParser, guarded_main

REPO = Path(__file__).resolve().parents[1]
GOAL_FILE_S = 30.0  # the yardstick: Ray's added time under 5 % of a file that takes this long
GOAL_SHARE = 0.05


def make_material(work: Path, files: int, frames: int) -> tuple[list[Path], Path]:
    """``files`` copies of one clip of ``frames`` frames, and the YOLOX stand-in."""
    from bench.detector_standins import FRAME_HW, standin_paths
    from export.synthetic.video import render_video

    clip = render_video(work / "clip", seed=0, hw=FRAME_HW)
    cap = cv2.VideoCapture(str(clip))
    fps = cap.get(cv2.CAP_PROP_FPS) or 15.0
    head = work / "rec" / "clip.mp4"
    head.parent.mkdir(parents=True, exist_ok=True)
    out = cv2.VideoWriter(str(head), cv2.VideoWriter_fourcc(*"mp4v"), fps, (FRAME_HW[1], FRAME_HW[0]))
    n = 0
    while n < frames:
        ok, img = cap.read()
        if not ok:  # loop the clip when it is shorter
            cap.release()
            cap = cv2.VideoCapture(str(clip))
            continue
        out.write(img)
        n += 1
    out.release()
    cap.release()
    paths = []
    for i in range(files):
        p = work / "rec" / f"rec{i:02d}.mp4"
        shutil.copy(head, p)
        paths.append(p)
    head.unlink()
    return paths, standin_paths(work / "det")["yolox"]


def timed(cmd: list[str]) -> tuple[float, subprocess.CompletedProcess]:
    t = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"error: {' '.join(cmd[:4])} ... exited {proc.returncode}: {proc.stderr.strip()[-400:]}")
    return wall, proc


def run_loop(videos: list[Path], model: Path, det: Path, out: Path) -> float:
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    for v in videos:
        timed([sys.executable, "-m", "runtime.cli", "--video", str(v), "--model", str(model), "--detector", str(det),
               "--output-json", str(out / f"{v.name}.jsonl"), "--device", "cpu", "--quiet"])
    return time.perf_counter() - t


def run_batch(rec: Path, model: Path, det: Path, out: Path, cpus_per_task: int,
              address: str | None = None) -> tuple[float, list[float]]:
    where = ["--address", address] if address else ["--num-cpus", "2"]
    wall, _ = timed([sys.executable, "-m", "runtime.batch.cli", str(rec), "--output-dir", str(out), "--model",
                     str(model), "--detector", str(det), "--device", "cpu", *where, "--cpus-per-task",
                     str(cpus_per_task), "--quiet"])
    entries = json.loads((out / "manifest.json").read_text())["recordings"]
    assert all(e["state"] == "done" for e in entries.values()), entries
    return wall, [e["time_s"] for e in entries.values()]


@contextlib.contextmanager
def running_cluster(cpus: int = 2):
    """A Ray head of ``cpus`` CPUs started with Ray's own command (``ray start --head --block``), its address;
    its process group is killed at the end. Ray 2.61 refuses a head without a token: the bench's own goes in
    RAY_AUTH_TOKEN while the head lives (hoe-batch, started from here, inherits it)."""
    token_before = os.environ.get("RAY_AUTH_TOKEN")
    os.environ["RAY_AUTH_TOKEN"] = token_before or secrets.token_hex(32)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    head = subprocess.Popen([str(Path(sys.executable).with_name("ray")), "start", "--head", "--block", "--port",
                             str(port), "--num-cpus", str(cpus), "--include-dashboard", "false",
                             "--disable-usage-stats", "--node-ip-address", "127.0.0.1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            env={**os.environ, "RAY_worker_niceness": "0"})  # as hoe-batch's local runtime
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=1):
                break
            time.sleep(0.5)
        time.sleep(5)  # the raylet registers after the GCS listens
        yield f"127.0.0.1:{port}"
    finally:
        os.killpg(head.pid, signal.SIGKILL)
        head.wait(timeout=30)
        if token_before is None:
            del os.environ["RAY_AUTH_TOKEN"]


def ray_parts(n_tasks: int = 200) -> tuple[float, float]:
    """(seconds for ray.init + ray.shutdown of a 2-CPU local runtime, ms per no-op task round trip)."""
    import ray

    from runtime.batch.schedule import connect

    t = time.perf_counter()
    connect(None, 2)

    @ray.remote(num_cpus=1, max_retries=0)
    def noop(i):
        return i

    ray.get(noop.remote(0))  # a worker process started
    t0 = time.perf_counter()
    for i in range(n_tasks):
        ray.get(noop.remote(i))
    per_task = (time.perf_counter() - t0) / n_tasks
    t1 = time.perf_counter()
    ray.shutdown()
    start_stop = (t0 - t) + (time.perf_counter() - t1)
    return start_stop, 1000.0 * per_task


def run(argv=None) -> int:
    p = CommandParser(prog="python -m bench.batch_throughput", description=__doc__.splitlines()[0])
    p.add_argument("--files", type=int, default=8)
    p.add_argument("--frames", type=int, default=150, help="frames per file (default 150)")
    p.add_argument("--model", default=str(REPO / "models" / "demo_tiny.onnx"))
    p.add_argument("--work", help="folder for the material and outputs (default: a temporary one, removed)")
    args = p.parse_args(argv)
    from bench.latency.machine import loadavg, machine_info

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="batch_bench_"))
    try:
        videos, det = make_material(work, args.files, args.frames)
        model = Path(args.model).resolve()
        info = machine_info()
        print(f"CPU {info.get('cpu_model', info['cpu'])}, {info['cpus']} cores, ISA {' '.join(info.get('isa', []))}; "
              f"load before {loadavg()}; {args.files} files x {args.frames} frames (768x576), model {model.name}, "
              "detector: YOLOX stand-in")
        frames = args.files * args.frames
        rows = []
        wall = run_loop(videos, model, det, work / "out_loop")
        rows.append(("loop of hoe-infer", wall, None))
        for name, cpt, at_once in (("hoe-batch 1 worker x 2 threads", 2, 1), ("hoe-batch 2 workers x 1 thread", 1, 2)):
            out = work / f"out_{cpt}"
            wall, task_s = run_batch(videos[0].parent, model, det, out, cpt)
            added = (wall - sum(task_s) / at_once) / len(task_s)
            rows.append((name, wall, (added, sum(task_s) / len(task_s))))
        with running_cluster(2) as address:
            name = "hoe-batch 2 workers x 1 thread, --address (a running cluster)"
            wall, task_s = run_batch(videos[0].parent, model, det, work / "out_joined", 1, address)
            rows.append((name, wall, ((wall - sum(task_s) / 2) / len(task_s), sum(task_s) / len(task_s))))
        start_stop, per_task_ms = ray_parts()
        print(f"load after {loadavg()}\n")
        print("| run | wall s | FPS (all files) | vs loop | task s per file | Ray adds per file | of a 30 s file |")
        print("|---|---|---|---|---|---|---|")
        loop_wall = rows[0][1]
        for name, wall, extra in rows:
            task, added = ("-", "-") if extra is None else (f"{extra[1]:.2f}", f"{extra[0]:.2f} s")
            share = "-" if extra is None else f"{100 * extra[0] / GOAL_FILE_S:.1f} %"
            print(f"| {name} | {wall:.1f} | {frames / wall:.1f} | {loop_wall / wall:.2f}x | {task} | {added} | "
                  f"{share} |")
        print(f"\nRay's own parts: local runtime start + stop {start_stop:.2f} s (once per batch); a no-op task's "
              f"round trip {per_task_ms:.2f} ms (submit to result, a warm worker)")
        best = rows[2]
        ok = best[2][0] < GOAL_SHARE * GOAL_FILE_S and best[1] <= loop_wall
        print(f"goal (Ray adds < {GOAL_SHARE * GOAL_FILE_S:.1f} s per file, 2 workers at least the loop's speed): "
              f"{'met' if ok else 'not met'}")
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    return 0


def main(argv=None) -> int:
    return guarded_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
