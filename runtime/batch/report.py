"""What a person sees of a batch: a progress line while it runs, a table per recording and the totals at the end.

The progress line (stderr; redrawn in place on a terminal, a full line every 10 s into a file, as
runtime/progress.py does) says recordings done / running / failed of those to do, the frames per second over all
workers, and the ETA:

    hoe-batch: 5/8 done, 2 running, 1 failed | 41.3 FPS over all workers | 3m12s elapsed, ETA 1m05s

FPS: frames written by all workers over the last ``RATE_WINDOW_S`` seconds (finished recordings plus the lines
the running ones have written so far). ETA: the frames still to do over that rate, where the frames still to do
are the bytes of the recordings not finished times the frames per byte of those finished in this run (before the
first one finishes there is no ETA).
"""
from __future__ import annotations

import sys
import time
from collections import deque
from dataclasses import dataclass

from runtime.progress import EVERY_S_PIPE, EVERY_S_TTY

RATE_WINDOW_S = 10.0


def duration(s: float | None) -> str:
    if s is None:
        return "-"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


@dataclass
class Counts:
    todo: int = 0
    done: int = 0
    failed: int = 0
    running: int = 0


class BatchProgress:
    """``update(counts, frames, remaining_bytes)`` as often as wanted; it draws at most every 0.25 s / 10 s."""

    def __init__(self, enabled: bool = True, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = EVERY_S_TTY if self.tty else EVERY_S_PIPE
        self.start = time.perf_counter()
        self._last_draw = self.start
        self._frames: deque = deque()  # (time, frames written so far)
        self.frames_per_byte: float | None = None
        self.drawn = False

    def fps(self) -> float | None:
        if len(self._frames) < 2:
            return None
        (t0, f0), (t1, f1) = self._frames[0], self._frames[-1]
        return (f1 - f0) / (t1 - t0) if t1 - t0 >= 1.0 else None

    def eta(self, remaining_bytes: int, live_frames: int) -> float | None:
        rate = self.fps()
        if not rate or self.frames_per_byte is None:
            return None
        return max(0.0, remaining_bytes * self.frames_per_byte - live_frames) / rate

    def line(self, c: Counts, remaining_bytes: int, live_frames: int) -> str:
        rate = self.fps()
        fps = f"{rate:.1f} FPS over all workers" if rate is not None else "- FPS"
        elapsed = time.perf_counter() - self.start
        return (f"hoe-batch: {c.done}/{c.todo} done, {c.running} running, {c.failed} failed | {fps} | "
                f"{duration(elapsed)} elapsed, ETA {duration(self.eta(remaining_bytes, live_frames))}")

    def update(self, c: Counts, frames: int, remaining_bytes: int, live_frames: int, force: bool = False) -> None:
        now = time.perf_counter()
        self._frames.append((now, frames))
        while len(self._frames) > 2 and now - self._frames[0][0] > RATE_WINDOW_S:
            self._frames.popleft()
        if self.enabled and (force or now - self._last_draw >= self.every_s):
            self._last_draw = now
            text = self.line(c, remaining_bytes, live_frames)
            self.stream.write(("\r" + text + "   ") if self.tty else (text + "\n"))
            self.stream.flush()
            self.drawn = True

    def close(self) -> None:
        if self.enabled and self.drawn and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def table(rows: list[dict], wall_s: float, width: int = 48) -> str:
    """The closing table: one row per recording of the batch (keys of ``manifest.Entry`` plus ``key`` and
    ``skipped``), then the totals."""
    head = f"{'recording':<{width}} {'state':<7} {'frames':>7} {'time':>7} {'FPS':>6} {'tries':>5}  node / error"
    lines = [head, "-" * len(head)]
    for r in rows:
        state = "skipped" if r["skipped"] else r["state"]
        fps = f"{r['frames'] / r['time_s']:.1f}" if r["time_s"] > 0 and not r["skipped"] else "-"
        name = r["key"] if len(r["key"]) <= width else "..." + r["key"][-(width - 3):]
        tail = f"error: {r['error']}" if r["error"] else (r["node"] or "")
        t = "-" if r["skipped"] else f"{r['time_s']:.1f}s"
        lines.append(f"{name:<{width}} {state:<7} {r['frames']:>7} {t:>7} {fps:>6} {r['attempts']:>5}  {tail}")
    ran = [r for r in rows if not r["skipped"]]
    frames = sum(r["frames"] for r in ran)
    done = sum(r["state"] == "done" for r in ran)
    failed = sum(r["state"] == "failed" for r in rows)
    skipped = sum(r["skipped"] for r in rows)
    lines.append("-" * len(head))
    lines.append(f"{len(rows)} recordings: {done} done, {skipped} skipped (done before), {failed} failed; "
                 f"{frames} frames in {duration(wall_s)} ({frames / wall_s if wall_s > 0 else 0:.1f} FPS over all "
                 "workers)")
    return "\n".join(lines)
