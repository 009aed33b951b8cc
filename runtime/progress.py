"""The one progress line every command shows on stderr (hoe-infer, export.train, bench.accuracy, ...).

On a terminal the line is redrawn in place at most every ``every_s`` seconds (0.25 s); into a file or a
pipe a full line is written every 10 s instead, so logs stay readable. The rate is measured over the last
second (what a live stream's user wants to see), the ETA over the whole run. No dependency: tqdm would
do the drawing, but not the per-second rate and the pipe-friendly behaviour without as much set-up.
"""
from __future__ import annotations

import sys
import time
from collections import deque

EVERY_S_TTY = 0.25
EVERY_S_PIPE = 10.0
RATE_WINDOW_S = 1.0


class ProgressLine:
    """``update(done, text)`` after each item; ``close()`` at the end. ``total=None`` for open-ended runs."""

    def __init__(self, total: int | None, label: str, unit: str = "items", enabled: bool = True, stream=None,
                 width: int = 24, every_s: float | None = None, window_s: float = RATE_WINDOW_S):
        self.total = total if total else None
        self.label, self.unit, self.enabled, self.width = label, unit, enabled, width
        self.window_s = window_s  # the rate's window
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s if every_s is not None else (EVERY_S_TTY if self.tty else EVERY_S_PIPE)
        self.start = time.perf_counter()
        self._last_draw = self.start
        self._times: deque = deque()  # (time, done) of the last window_s seconds
        self.text = ""
        self.done = 0
        self.drawn = False

    def rate(self) -> float | None:
        """Items per second over the last ``window_s`` seconds (None before two updates)."""
        if len(self._times) < 2:
            return None
        (t0, d0), (t1, d1) = self._times[0], self._times[-1]
        return (d1 - d0) / (t1 - t0) if t1 > t0 else None

    def update(self, done: int, text: str | None = None, force: bool = False) -> None:
        now = time.perf_counter()
        self.done = done
        if text is not None:
            self.text = text
        self._times.append((now, done))
        while len(self._times) > 2 and now - self._times[0][0] > self.window_s:
            self._times.popleft()
        finished = self.total is not None and done >= self.total
        if self.enabled and (force or finished or now - self._last_draw >= self.every_s):
            self._draw(now)

    def line(self, now: float | None = None) -> str:
        now = time.perf_counter() if now is None else now
        elapsed = now - self.start
        rate = self.rate()
        parts = [self.label]
        if self.total:
            frac = min(self.done / self.total, 1.0)
            eta = elapsed / frac - elapsed if frac > 0 else 0.0
            parts += [f"[{'#' * int(round(frac * self.width)):<{self.width}}]", f"{self.done}/{self.total}",
                      f"{100.0 * frac:5.1f}%"]
        else:
            parts.append(str(self.done))
            eta = None
        parts.append(f"{rate:6.1f} {self.unit}/s" if rate is not None else f"{'-':>6} {self.unit}/s")
        if self.text:
            parts.append(self.text)
        parts.append(f"{elapsed:5.0f}s" + (f" eta {eta:4.0f}s" if eta is not None else ""))
        return " ".join(parts)

    def _draw(self, now: float) -> None:
        self._last_draw = now
        line = self.line(now)
        self.stream.write(("\r" + line + "   ") if self.tty else (line + "\n"))
        self.stream.flush()
        self.drawn = True

    def close(self) -> None:
        """Ends the line on a terminal (nothing is written when nothing was drawn)."""
        if self.enabled and self.drawn and self.tty:
            self.stream.write("\n")
            self.stream.flush()
