"""The demo's per-phase table: raw, gated and smoothed heading error in each phase of the clip and overall.

Inputs: hoe-infer's JSON lines (``results.jsonl``, one object per frame) and the clip's ground truth
(``gt.json``: per frame its phase name, the label in degrees, and the visible figure's box or null when the
figure is hidden). The clip has one figure, so the tracked person of a frame is its first reported person
(after the pillar the tracker may start a new track with a new id: it is still the same figure).

The three headings of a person (runtime/pipeline.py): **raw** = ``deg_continuous``, the model's own
estimate this frame (the circular mean of its probabilities around the peak); **gated** = ``gated_deg``, the
confidence gate's pick among the last estimates; **smoothed** = ``smoothed_deg``, the temporal filter's output,
which is what a robot reads.

The error of a heading h against the label g is the angle between them, in [0, 180] degrees
(``runtime.metrics.angular_error_deg``). A frame counts for a heading when the figure is visible, a person is
reported and that heading is not null; a phase's MAE is the mean error over its counted frames, "whole clip"
the mean over all of them. Each heading is averaged over its own frames (a smoothed heading exists on frames
without an estimate, a gated one may not), and the table shows the counts.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.metrics import angular_error_deg

# table column -> the JSON field it reads
HEADINGS = {"raw": "deg_continuous", "gated": "gated_deg", "smoothed": "smoothed_deg"}
WHOLE_CLIP = "whole clip"


@dataclass
class FrameRow:
    """One frame of the clip: its ground truth and the tracked person's outputs (None where absent)."""

    frame: int
    time_s: float
    phase: str
    gt_deg: float
    visible: bool  # the figure is in view (gt box not null)
    person_id: int | None = None
    raw: float | None = None
    gated: float | None = None
    smoothed: float | None = None
    confidence: float | None = None

    def heading(self, column: str) -> float | None:
        return getattr(self, column)


def read_rows(results: Path, gt_path: Path) -> list[FrameRow]:
    """One FrameRow per ground-truth frame, in frame order, with the first reported person's headings."""
    gt = json.loads(Path(gt_path).read_text())["frames"]
    persons = {}
    for line in Path(results).read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            if rec["persons"]:
                persons[rec["frame"]] = rec["persons"][0]
    rows = []
    for g in gt:
        row = FrameRow(frame=g["frame"], time_s=g["time_s"], phase=g["phase"], gt_deg=g["deg"],
                       visible=g["box"] is not None)
        p = persons.get(g["frame"])
        if p is not None:
            row.person_id = p["id"]
            row.raw, row.gated, row.smoothed = (p[HEADINGS[c]] for c in ("raw", "gated", "smoothed"))
            row.confidence = p["confidence"]
        rows.append(row)
    return rows


def phase_names(rows: list[FrameRow]) -> list[str]:
    """The clip's phases in the order they happen."""
    return list(dict.fromkeys(r.phase for r in rows))


def phase_table(rows: list[FrameRow]) -> dict[str, dict[str, dict]]:
    """{phase or "whole clip": {heading: {"mae": deg or None, "n": frames}}} (see the module docstring)."""
    table = {}
    for name in [*phase_names(rows), WHOLE_CLIP]:
        sel = [r for r in rows if r.visible and (name == WHOLE_CLIP or r.phase == name)]
        table[name] = {}
        for column in HEADINGS:
            pairs = [(r.heading(column), r.gt_deg) for r in sel if r.heading(column) is not None]
            err = angular_error_deg([p for p, _ in pairs], [g for _, g in pairs]) if pairs else np.zeros(0)
            table[name][column] = {"mae": float(err.mean()) if err.size else None, "n": int(err.size)}
    return table


def format_table(table: dict[str, dict[str, dict]]) -> str:
    """The table as aligned text: one row per phase, then the whole clip; MAE in degrees, frames counted."""
    cols = list(HEADINGS)
    lines = [f"{'phase':<12}" + "".join(f"{c + ' MAE':>14}" for c in cols) + f"{'frames':>9}",
             "-" * (12 + 14 * len(cols) + 9)]
    for name, row in table.items():
        if name == WHOLE_CLIP:
            lines.append(lines[1])
        cells = "".join(f"{'-' if row[c]['mae'] is None else format(row[c]['mae'], '.1f'):>14}" for c in cols)
        lines.append(f"{name:<12}{cells}{max(row[c]['n'] for c in cols):>9}")
    return "\n".join(lines)


def smoothing_check(table: dict[str, dict[str, dict]]) -> str | None:
    """None when the smoothed heading is no worse than raw over the whole clip, else the one-line reason."""
    whole = table[WHOLE_CLIP]
    raw, smoothed = whole["raw"]["mae"], whole["smoothed"]["mae"]
    if raw is None or smoothed is None:
        return "no heading was reported for the visible figure: nothing to compare"
    if smoothed > raw:
        return (f"smoothed heading MAE {smoothed:.1f} deg is worse than raw {raw:.1f} deg on the whole clip: "
                f"the temporal filter (runtime/heading/temporal.py) makes the heading worse")
    return None
