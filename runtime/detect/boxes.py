"""Person boxes from outside (``hoe-infer --boxes FILE``), for robots that already run a detector.

File format: JSON lines, one object per frame that has boxes::

    {"frame": 0, "boxes": [[x1, y1, x2, y2], [x1, y1, x2, y2, score]]}
    {"frame": 3, "boxes": []}

- ``frame``: the 0-based frame index in the source (a non-negative integer); each frame at most once.
- ``boxes``: frame-pixel corners with x2 > x1 and y2 > y1, optionally a score (default 1.0).
- Other keys (e.g. a timestamp) are ignored; blank lines are skipped.
- A frame not in the file has no persons (``Detections.empty()``).

Limits, so a file from elsewhere cannot make the runtime allocate without bound: a line may hold at most
``MAX_LINE_BYTES`` and a frame at most ``MAX_BOXES_PER_FRAME`` boxes. The whole file is read and checked when
the object is made, so a bad line stops the run before any output
is written, with a HoeError naming the file and the line number. ``ExternalBoxes`` is a
``runtime.types.PersonSource``: ``boxes(frame)`` returns the boxes of ``frame.index``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from runtime.errors import HoeError
from runtime.types import Detections, Frame

MAX_LINE_BYTES = 1 << 20  # 1 MiB: about 20,000 boxes of five numbers
MAX_BOXES_PER_FRAME = 10_000


class ExternalBoxes:
    """Per-frame boxes read from a JSON lines file (see the module docstring)."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise HoeError(f"boxes file not found: {self.path}")
        self._frames: dict[int, Detections] = {}
        first_line: dict[int, int] = {}
        for lineno, line in self._lines():
            if not line.strip():
                continue
            index, dets = self._parse_line(line, lineno)
            if index in first_line:
                raise HoeError(f"{self.path}:{lineno}: frame {index} already given on line {first_line[index]}; "
                               "put all boxes of a frame on one line")
            first_line[index] = lineno
            self._frames[index] = dets

    def _lines(self):
        """(line number, text) of each line, each read with a bounded size."""
        try:
            with open(self.path, encoding="utf-8", newline="\n") as f:  # only \n ends a line, as editors count
                lineno = 0
                while True:
                    line = f.readline(MAX_LINE_BYTES + 1)
                    if not line:
                        return
                    lineno += 1
                    if len(line) > MAX_LINE_BYTES:
                        raise HoeError(f"{self.path}:{lineno}: line longer than {MAX_LINE_BYTES} characters; one "
                                       f"line holds one frame's boxes (at most {MAX_BOXES_PER_FRAME})")
                    yield lineno, line
        except (OSError, UnicodeDecodeError) as e:
            raise HoeError(f"cannot read boxes file {self.path}: {e}") from None

    def _parse_line(self, line: str, lineno: int) -> tuple[int, Detections]:
        where = f"{self.path}:{lineno}"
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as e:
            raise HoeError(f"{where}: not valid JSON ({e.msg}); expected "
                           '{"frame": i, "boxes": [[x1, y1, x2, y2, score?], ...]}') from None
        if not isinstance(obj, dict) or "frame" not in obj or "boxes" not in obj:
            raise HoeError(f'{where}: expected an object with "frame" and "boxes", got {line.strip()[:80]}')
        index = obj["frame"]
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise HoeError(f'{where}: "frame" must be a non-negative integer, got {index!r}')
        raw = obj["boxes"]
        if not isinstance(raw, list):
            raise HoeError(f'{where}: "boxes" must be a list of [x1, y1, x2, y2] or [x1, y1, x2, y2, score]')
        if len(raw) > MAX_BOXES_PER_FRAME:
            raise HoeError(f"{where}: {len(raw)} boxes in one frame; at most {MAX_BOXES_PER_FRAME} are accepted")
        boxes, scores = [], []
        for k, b in enumerate(raw):
            ok = (isinstance(b, list) and len(b) in (4, 5)
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in b))
            if not ok:
                raise HoeError(f"{where}: box {k} is {json.dumps(b)[:80]}; expected [x1, y1, x2, y2] or "
                               "[x1, y1, x2, y2, score] with finite numbers")
            if not (b[2] > b[0] and b[3] > b[1]):
                raise HoeError(f"{where}: box {k} {b} has no area; expected x2 > x1 and y2 > y1 (corners, not "
                               "x, y, width, height?)")
            boxes.append([float(v) for v in b[:4]])
            scores.append(float(b[4]) if len(b) == 5 else 1.0)
        order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
        return index, Detections(np.asarray(boxes, np.float32).reshape(-1, 4)[order],
                                 np.asarray(scores, np.float32)[order])

    def for_frame(self, index: int) -> Detections:
        """The boxes of frame ``index``, highest score first; no line for it -> no persons."""
        dets = self._frames.get(int(index))
        if dets is None:
            return Detections.empty()
        return Detections(dets.boxes.copy(), dets.scores.copy())

    def __call__(self, frame: Frame) -> Detections:
        return self.for_frame(frame.index)

    def warmup(self, frame_hw: tuple[int, int], runs: int = 2) -> None:
        """Nothing to warm: the file was read when the object was made."""

    @property
    def frames(self) -> list[int]:
        """The frame indices present in the file, ascending."""
        return sorted(self._frames)

    def __len__(self) -> int:
        return len(self._frames)
