"""``heading.png``: the tracked person's heading over time, drawn with OpenCV, and ``heading.json``, its data.

Why OpenCV and not matplotlib: OpenCV is already a runtime dependency (opencv-python-headless), so the
picture costs the demo's install nothing. matplotlib does land in the runtime install today, but only as a
dependency of filterpy, which the runtime does not need it for; a picture that leaned on it would break the
day filterpy drops it, and a ``demo`` extra for it would be one more install step for one figure.

Layout (pixels, origin top-left):

- top panel, heading 0..360 deg (0 at the bottom) against time in seconds: the ground truth (black; light
  grey where the figure is hidden behind the pillar or out of view), raw estimates (orange dots), the gate's
  pick (blue line) and the smoothed heading (green, thicker), drawn in that order, so a later series covers
  an earlier one where they coincide;
- bottom panel, the model's confidence 0..1 (purple) on the same time axis;
- both panels shaded per phase of the clip, the phase names above the top panel; legend on the right.

A heading line joins two consecutive frames along the shorter way round the circle: a step from 355 to 5 deg
is drawn up to the top edge and on from the bottom edge, not as a jump across the panel.

The mapping is linear: x = x0 + (t - t0) / (t1 - t0) * (x1 - x0); a heading v sits at
y = y_bottom - v / 360 * (y_bottom - y_top), a confidence c at y = y_bottom - c * (y_bottom - y_top) of its panel.
``heading.json`` holds the axes (pixel bounds and ranges), the phases and every plotted point, so a reader
(tests/test_demo.py) can check the picture against results.jsonl and gt.json.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from demo.phases import FrameRow, phase_names
from runtime.errors import HoeError

WIDTH, HEIGHT = 1280, 760
LEFT, RIGHT_PANEL = 70, 210  # left margin (tick labels); right column (legend)
HEADING_BOX = (110, 520)  # y top, y bottom of the heading panel
CONF_BOX = (570, 720)  # y top, y bottom of the confidence panel
WHITE, GRID, TEXT = (255, 255, 255), (215, 215, 215), (40, 40, 40)
# BGR colours; LINE_8 drawing (no anti-aliasing), so a drawn pixel has exactly its series' colour
COLOURS = {
    "gt": (0, 0, 0),
    "gt_hidden": (170, 170, 170),
    "raw": (0, 140, 255),
    "gated": (200, 100, 20),
    "smoothed": (40, 170, 40),
    "confidence": (160, 40, 150),
}
SERIES_ORDER = ("gt", "raw", "gated", "smoothed")  # drawing order of the heading panel
PHASE_SHADES = ((246, 240, 232), (232, 244, 248), (240, 232, 246), (232, 246, 236), (244, 244, 228))
LABELS = {"gt": "ground truth", "raw": "raw (model)", "gated": "gated", "smoothed": "smoothed",
          "confidence": "confidence"}
FONT = cv2.FONT_HERSHEY_SIMPLEX


class Axes:
    """The linear mapping of the module docstring."""

    def __init__(self, t0: float, t1: float):
        self.x0, self.x1 = LEFT, WIDTH - RIGHT_PANEL
        self.t0, self.t1 = t0, t1

    def x(self, t: float) -> int:
        return int(round(self.x0 + (t - self.t0) / (self.t1 - self.t0) * (self.x1 - self.x0)))

    @staticmethod
    def y_heading(v: float) -> int:
        top, bottom = HEADING_BOX
        return int(round(bottom - v / 360.0 * (bottom - top)))

    @staticmethod
    def y_conf(c: float) -> int:
        top, bottom = CONF_BOX
        return int(round(bottom - c * (bottom - top)))

    def to_json(self) -> dict:
        return {"x_px": [self.x0, self.x1], "t_s": [self.t0, self.t1], "heading_y_px": list(HEADING_BOX),
                "heading_deg": [0.0, 360.0], "confidence_y_px": list(CONF_BOX), "confidence": [0.0, 1.0]}


def phase_spans(rows: list[FrameRow], t_end: float) -> list[tuple[str, float, float]]:
    """(name, start s, end s) per phase: a phase runs from its first frame to the next phase's first frame."""
    names = phase_names(rows)
    starts = [next(r.time_s for r in rows if r.phase == n) for n in names]
    return [(n, s, e) for n, s, e in zip(names, starts, [*starts[1:], t_end])]


def _heading_segment(img, ax: Axes, ta: float, va: float, tb: float, vb: float, colour, thickness: int) -> None:
    """Join (ta, va) to (tb, vb) the shorter way round the circle, split where it leaves 0..360."""
    d = (vb - va + 180.0) % 360.0 - 180.0  # signed shortest difference, in [-180, 180)
    end = va + d
    edge = 360.0 if end > 360.0 else 0.0 if end < 0.0 else None
    if edge is None:
        cv2.line(img, (ax.x(ta), ax.y_heading(va)), (ax.x(tb), ax.y_heading(end)), colour, thickness, cv2.LINE_8)
        return
    tm = ta + (edge - va) / d * (tb - ta)
    cv2.line(img, (ax.x(ta), ax.y_heading(va)), (ax.x(tm), ax.y_heading(edge)), colour, thickness, cv2.LINE_8)
    cv2.line(img, (ax.x(tm), ax.y_heading(360.0 - edge)), (ax.x(tb), ax.y_heading(vb)), colour, thickness,
             cv2.LINE_8)


MAX_GAP = 3  # frames: values this close are joined by a line (the default HOE cadence is every 3rd frame)


def _polyline(img, ax: Axes, points: list[tuple[int, float, float]], colour, thickness: int, heading: bool):
    """A dot at every value and a line between values at most MAX_GAP frames apart (points: (frame, t, value)),
    so a series with a value on every 3rd frame only (the raw estimate under the default cadence) is drawn."""
    for _, t, v in points:
        cv2.circle(img, (ax.x(t), ax.y_heading(v) if heading else ax.y_conf(v)), max(thickness, 2), colour, -1,
                   cv2.LINE_8)
    for (fa, ta, va), (fb, tb, vb) in zip(points, points[1:]):
        if fb - fa > MAX_GAP:
            continue
        if heading:
            _heading_segment(img, ax, ta, va, tb, vb, colour, thickness)
        else:
            cv2.line(img, (ax.x(ta), ax.y_conf(va)), (ax.x(tb), ax.y_conf(vb)), colour, thickness, cv2.LINE_8)


def _text(img, text: str, org, scale: float = 0.45, colour=TEXT, thickness: int = 1) -> None:
    cv2.putText(img, text, org, FONT, scale, colour, thickness, cv2.LINE_AA)


def series(rows: list[FrameRow]) -> dict[str, list[tuple[int, float, float]]]:
    """Every plotted point, (frame, t, value) per series: ground truth on visible and hidden frames apart,
    the tracked person's raw, gated and smoothed headings and confidence where reported."""
    out = {"gt": [(r.frame, r.time_s, r.gt_deg) for r in rows if r.visible],
           "gt_hidden": [(r.frame, r.time_s, r.gt_deg) for r in rows if not r.visible]}
    for name in ("raw", "gated", "smoothed", "confidence"):
        out[name] = [(r.frame, r.time_s, getattr(r, name)) for r in rows if getattr(r, name) is not None]
    return out


def draw_heading(rows: list[FrameRow], png: Path, title: str) -> Path:
    """Draw heading.png (see the module docstring) and write heading.json beside it; returns the JSON path."""
    if len(rows) < 2:
        raise HoeError(f"cannot draw {png}: the clip has {len(rows)} frame(s)")
    dt = rows[1].time_s - rows[0].time_s
    ax = Axes(rows[0].time_s, rows[-1].time_s + dt)
    spans = phase_spans(rows, ax.t1)
    pts = series(rows)
    img = np.full((HEIGHT, WIDTH, 3), WHITE, np.uint8)
    _text(img, title, (LEFT, 32), 0.6, thickness=1)
    for i, (name, s, e) in enumerate(spans):
        shade = PHASE_SHADES[i % len(PHASE_SHADES)]
        for top, bottom in (HEADING_BOX, CONF_BOX):
            cv2.rectangle(img, (ax.x(s), top), (ax.x(e), bottom), shade, -1)
        _text(img, name, (ax.x(s) + 4, HEADING_BOX[0] - 10), 0.5)
    for v in (0, 90, 180, 270, 360):
        y = ax.y_heading(v)
        cv2.line(img, (ax.x0, y), (ax.x1, y), GRID, 1, cv2.LINE_8)
        _text(img, f"{v}", (LEFT - 38, y + 5))
    for c in (0.0, 0.5, 1.0):
        y = ax.y_conf(c)
        cv2.line(img, (ax.x0, y), (ax.x1, y), GRID, 1, cv2.LINE_8)
        _text(img, f"{c:.1f}", (LEFT - 38, y + 5))
    for t in range(int(np.ceil(ax.t0)), int(ax.t1) + 1):
        for _, bottom in (HEADING_BOX, CONF_BOX):
            cv2.line(img, (ax.x(t), bottom), (ax.x(t), bottom + 5), TEXT, 1, cv2.LINE_8)
            _text(img, f"{t}", (ax.x(t) - 5, bottom + 20), 0.4)
    _text(img, "heading (deg)", (8, HEADING_BOX[0] - 30), 0.45)
    _text(img, "confidence", (8, CONF_BOX[0] - 12), 0.45)
    _text(img, "time (s)", (ax.x1 - 60, CONF_BOX[1] + 36), 0.45)
    for f, t, v in pts["gt_hidden"]:
        cv2.circle(img, (ax.x(t), ax.y_heading(v)), 1, COLOURS["gt_hidden"], -1, cv2.LINE_8)
    _polyline(img, ax, pts["gt"], COLOURS["gt"], 2, heading=True)
    for f, t, v in pts["raw"]:
        cv2.circle(img, (ax.x(t), ax.y_heading(v)), 2, COLOURS["raw"], -1, cv2.LINE_8)
    _polyline(img, ax, pts["gated"], COLOURS["gated"], 1, heading=True)
    _polyline(img, ax, pts["smoothed"], COLOURS["smoothed"], 2, heading=True)
    _polyline(img, ax, pts["confidence"], COLOURS["confidence"], 1, heading=False)
    for f, t, v in pts["confidence"]:
        cv2.circle(img, (ax.x(t), ax.y_conf(v)), 1, COLOURS["confidence"], -1, cv2.LINE_8)
    for box in (HEADING_BOX, CONF_BOX):
        cv2.rectangle(img, (ax.x0, box[0]), (ax.x1, box[1]), TEXT, 1, cv2.LINE_8)
    lx = ax.x1 + 20
    for i, name in enumerate(("gt", "gt_hidden", "raw", "gated", "smoothed", "confidence")):
        y = HEADING_BOX[0] + 20 + 26 * i
        cv2.line(img, (lx, y), (lx + 28, y), COLOURS[name], 3, cv2.LINE_8)
        _text(img, LABELS.get(name, "truth, hidden"), (lx + 36, y + 5))
    if not cv2.imwrite(str(png), img):
        raise HoeError(f"cannot write {png}")
    data = {"png": Path(png).name, "size": [WIDTH, HEIGHT], "axes": ax.to_json(),
            "phases": [[n, s, e] for n, s, e in spans], "colours_bgr": COLOURS, "drawing_order": SERIES_ORDER,
            "series": {k: [list(p) for p in v] for k, v in pts.items()}}
    json_path = Path(png).with_suffix(".json")
    json_path.write_text(json.dumps(data))
    return json_path
