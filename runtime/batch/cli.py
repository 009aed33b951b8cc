"""``hoe-batch``: hoe-infer over many recordings, on a Ray cluster or a local Ray runtime (docs/batch.md).

    hoe-batch /data/recordings --output-dir /data/hoe --model parthoe_s.onnx --detector yolox_nano.onnx \\
              --address auto --output-video

The steps: find the recordings (runtime/batch/inputs.py), hash the model files and the options, read the
manifest (runtime/batch/manifest.py) and skip what it says is done with the same hashes, remove temporary
outputs an earlier batch left, then one Ray task per recording (runtime/batch/schedule.py), the manifest saved
after every change, a progress line, and the closing table (runtime/batch/report.py) on stdout.

Exit status (runtime/errors.py): 0 every recording done (or skipped as done before); 1 one ``error:`` line
(no input found, a model file missing, Ray not installed or the cluster unreachable, another hoe-batch on the
same output folder); 2 bad usage (also an option hoe-infer refuses, found by the first task); 3 at least one
recording failed (the table and the manifest say which and why; the others are done); 130 interrupted (the
running tasks are stopped, their temporary outputs removed, the manifest saved).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from runtime.batch.inputs import OUTPUT_SUFFIXES, find_recordings, output_paths, stale_temps
from runtime.batch.manifest import Manifest
from runtime.batch.options import (
    FILE_OPTIONS,
    build_parser,
    check_args,
    file_digest,
    infer_options,
    options_digest,
    output_kinds,
)
from runtime.batch.report import BatchProgress, Counts, table
from runtime.batch.schedule import Finished, Scheduler, connect, ship
from runtime.batch.task import Job, ShippedFile, remove_outputs
from runtime.errors import EXIT_BROKEN, EXIT_OK, EXIT_USAGE, HoeError, guarded_main

LOCK_NAME = ".hoe-batch.lock"


@contextlib.contextmanager
def output_lock(out_dir: Path):
    """One hoe-batch per output folder at a time (an advisory lock on a file in it)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / LOCK_NAME, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            raise HoeError(f"another hoe-batch is writing to {out_dir} ({f.read().strip() or 'pid unknown'}): "
                           "wait for it, or choose another --output-dir") from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} on {os.uname().nodename}\n")
        f.flush()
        yield


def shipped_files(options: dict) -> dict[str, ShippedFile]:
    """The files the options name (model, detector, camera_info), hashed; HoeError for a missing one."""
    files = {}
    for dest in FILE_OPTIONS:
        path = options.get(dest)
        if path is None:
            continue
        p = Path(path).resolve()
        if not p.is_file():
            raise HoeError(f"--{dest.replace('_', '-')} {path}: file not found")
        files[dest] = ShippedFile(str(p), file_digest(p), p.stat().st_size)
    return files


class LiveFrames:
    """Frames the running attempts have written so far: the lines of their temporary JSON lines files, read
    incrementally (only the bytes added since the last look)."""

    def __init__(self):
        self._seen: dict[str, tuple[int, int]] = {}  # temp path -> (bytes read, lines)

    def count(self, attempts) -> int:
        frames = 0
        keep = {}
        for a in attempts:
            path = str(a.job.temps()["json"])
            offset, lines = self._seen.get(path, (0, 0))
            try:
                with open(path, "rb") as f:
                    f.seek(offset)
                    data = f.read()
            except OSError:
                continue
            keep[path] = (offset + len(data), lines + data.count(b"\n"))
            frames += keep[path][1]
        self._seen = keep
        return frames


def run(argv=None) -> int:
    args = build_parser().parse_args(argv)
    check_args(args)
    start = time.perf_counter()
    out_dir = Path(args.output_dir).resolve()
    recordings = find_recordings(args.inputs, out_dir)
    options = infer_options(args)
    kinds = output_kinds(args)
    files = shipped_files(options)
    hashes = {dest: f.sha256 for dest, f in files.items()}
    opt_sha, model_sha = options_digest(options, kinds, hashes), hashes["model"]
    with output_lock(out_dir):
        manifest = Manifest(out_dir)
        manifest.settings = {"hoe-infer": {k: v for k, v in options.items() if v not in (None, False)},
                             "outputs": list(kinds), "options_sha256": opt_sha, "model_sha256": model_sha}
        todo = [r for r in recordings if args.force or not manifest.is_done(r, opt_sha, model_sha, out_dir)]
        skipped = {r.key for r in recordings} - {r.key for r in todo}
        for r in todo:  # what an earlier, killed batch left half-written
            for final in output_paths(out_dir, r.key, tuple(OUTPUT_SUFFIXES)).values():
                remove_outputs(stale_temps(final))
        rows = _run_todo(args, todo, manifest, out_dir, options, kinds, files, opt_sha, model_sha)
        manifest.save()
    wall = time.perf_counter() - start
    by_key = {r.key: r for r in recordings}
    table_rows = [{"key": k, "skipped": k in skipped, **vars(manifest.entries[k])} for k in sorted(by_key)]
    if not args.quiet:
        print(table(table_rows, wall))
    if rows.usage_error is not None:
        print(f"error: {rows.usage_error}", file=sys.stderr)
        return EXIT_USAGE
    return EXIT_BROKEN if any(r["state"] == "failed" for r in table_rows) else EXIT_OK


@dataclass
class TodoResult:
    usage_error: str | None = None  # the line of an option hoe-infer refused (the batch stopped on it)


def _run_todo(args, todo, manifest, out_dir, options, kinds, files, opt_sha, model_sha):
    result = TodoResult()
    for r in todo:
        e = manifest.entry(r)
        e.state, e.error, e.frames, e.time_s = "pending", None, 0, 0.0
    manifest.save()
    if not todo:
        return result
    ray = connect(args.address, args.num_cpus)
    try:
        files = ship(ray, files, args.ship_limit_mb * 1e6)
        jobs = [Job(r.key, r.kind, r.source, {k: str(p) for k, p in output_paths(out_dir, r.key, kinds).items()},
                    "", options, files) for r in todo]
        by_key = {r.key: r for r in todo}
        counts = Counts(todo=len(todo))
        progress = BatchProgress(enabled=not args.quiet)
        live = LiveFrames()
        totals = {"frames": 0, "done_bytes": 0, "done_frames": 0, "open_bytes": sum(r.size for r in todo)}

        def on_start(key, number, job):
            e = manifest.entries[key]
            e.state, e.attempts = "running", number
            manifest.save()

        def on_finish(f: Finished):
            rec, e = by_key[f.key], manifest.entries[f.key]
            o = f.outcome
            e.error, e.attempts = f.error, f.attempts
            e.options_sha256, e.model_sha256 = opt_sha, model_sha
            e.input_size, e.input_mtime_ns = rec.size, rec.mtime_ns
            e.frames, e.time_s = (o.frames, round(o.time_s, 3)) if o else (0, 0.0)
            e.node = f"{o.node} {o.node_id[:8]}".strip() if o else e.node
            kept = f.state == "done" or (o is not None and o.status == EXIT_BROKEN)  # broken: frames before it
            e.outputs = {k: os.path.relpath(p, out_dir) for k, p in output_paths(out_dir, f.key, kinds).items()
                         if kept and p.exists()}
            manifest.finish(e, f.state)
            manifest.save()
            counts.done += f.state == "done"
            counts.failed += f.state == "failed"
            totals["frames"] += e.frames
            totals["open_bytes"] -= rec.size
            if f.state == "done" and e.frames:
                totals["done_bytes"] += rec.size
                totals["done_frames"] += e.frames
                progress.frames_per_byte = totals["done_frames"] / max(1, totals["done_bytes"])

        def on_poll(attempts):
            frames = live.count(attempts)
            counts.running = sum(a.job.claim().exists() for a in attempts)  # started, not only queued
            progress.update(counts, totals["frames"] + frames, totals["open_bytes"], frames)

        scheduler = Scheduler(ray, jobs, args.cpus_per_task, args.retries, on_start, on_finish, on_poll)
        try:
            scheduler.run()
        finally:  # what was cancelled (Ctrl-C, or a usage error) did not run to its end
            for r in todo:
                if manifest.entries[r.key].state == "running":
                    manifest.entries[r.key].state = "pending"
            manifest.save()
            progress.close()
        result.usage_error = scheduler.usage_error
    finally:
        ray.shutdown()
    return result


def main(argv: list[str] | None = None) -> int:
    return guarded_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
