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

import time
from dataclasses import dataclass

from runtime.progress import ProgressLine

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


class BatchProgress(ProgressLine):
    """``update(counts, frames, remaining_bytes, live_frames)`` as often as wanted; the drawing (at most every
    0.25 s in place on a terminal, a full line every 10 s into a file) and ``close`` are ProgressLine's."""

    def __init__(self, enabled: bool = True, stream=None):
        super().__init__(None, "hoe-batch", unit="frames", enabled=enabled, stream=stream, window_s=RATE_WINDOW_S)
        self.frames_per_byte: float | None = None
        self._view = (Counts(), 0, 0)  # the counts, the bytes still to do and the live frames of the last update

    def fps(self) -> float | None:
        """Frames a second over the window, once the window spans a second."""
        if len(self._times) < 2 or self._times[-1][0] - self._times[0][0] < 1.0:
            return None
        return self.rate()

    def eta(self, remaining_bytes: int, live_frames: int) -> float | None:
        rate = self.fps()
        if not rate or self.frames_per_byte is None:
            return None
        return max(0.0, remaining_bytes * self.frames_per_byte - live_frames) / rate

    def line(self, now: float | None = None) -> str:
        c, remaining_bytes, live_frames = self._view
        rate = self.fps()
        fps = f"{rate:.1f} FPS over all workers" if rate is not None else "- FPS"
        elapsed = (time.perf_counter() if now is None else now) - self.start
        return (f"hoe-batch: {c.done}/{c.todo} done, {c.running} running, {c.failed} failed | {fps} | "
                f"{duration(elapsed)} elapsed, ETA {duration(self.eta(remaining_bytes, live_frames))}")

    def update(self, c: Counts, frames: int, remaining_bytes: int, live_frames: int, force: bool = False) -> None:
        self._view = (c, remaining_bytes, live_frames)
        super().update(frames, force=force)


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
