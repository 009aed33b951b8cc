"""The check's figures: per comparison (a heading against a reference), the wrapped errors' MAE, median, share
within 22.5 and 45 degrees and the front/back flip rate, over all its person-frames, per distance band and per
"seen from" sector; a markdown table and a plot.

- error e = ((a - r + 180) mod 360) - 180, |e| in [0, 180];
- flip: |e| >= ``FLIP_DEG`` (135): the heading points the opposite way to the reference, the front/back
  confusion orientation models are known for (within 45 degrees of the reversed reference);
- distance band: metres from the camera's ground point where the camera geometry is known (``BANDS_M``),
  else the box height in pixels (``BANDS_PX``, a taller box is a nearer person);
- seen from: the reference heading's quarter (MEBOW): back (315-45, the back is seen), left (45-135, facing
  image-left), front (135-225), right (225-315).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FLIP_DEG = 135.0
BANDS_M = (0.0, 3.0, 6.0, 10.0, float("inf"))
BANDS_PX = (0.0, 60.0, 90.0, 130.0, float("inf"))
SECTORS = (("back", 315.0, 45.0), ("left", 45.0, 135.0), ("front", 135.0, 225.0), ("right", 225.0, 315.0))


def wrapped(a, b) -> np.ndarray:
    """Signed a - b in [-180, 180), degrees."""
    return (np.asarray(a, np.float64) - np.asarray(b, np.float64) + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class Figures:
    n: int
    mae: float
    median: float
    within_22: float  # share, 0-1
    within_45: float
    flips: float

    @classmethod
    def of(cls, errors) -> Figures:
        e = np.abs(np.asarray(errors, np.float64))
        if not len(e):
            return cls(0, *(float("nan"),) * 5)
        return cls(len(e), float(e.mean()), float(np.median(e)), float(np.mean(e <= 22.5)), float(np.mean(e <= 45.0)),
                   float(np.mean(e >= FLIP_DEG)))

    def cells(self) -> list[str]:
        if not self.n:
            return ["0", "-", "-", "-", "-", "-"]
        return [str(self.n), f"{self.mae:.1f}", f"{self.median:.1f}", f"{100 * self.within_22:.0f} %",
                f"{100 * self.within_45:.0f} %", f"{100 * self.flips:.1f} %"]


def sector_of(ref_deg) -> np.ndarray:
    """Index into ``SECTORS`` of each reference heading."""
    r = np.asarray(ref_deg, np.float64) % 360.0
    return np.where((r >= 315) | (r < 45), 0, np.where(r < 135, 1, np.where(r < 225, 2, 3)))


def band_labels(ground: bool) -> list[str]:
    edges, unit = (BANDS_M, "m") if ground else (BANDS_PX, "px high")
    return [f"{lo:g}-{hi:g} {unit}" if np.isfinite(hi) else f">= {lo:g} {unit}" for lo, hi in zip(edges, edges[1:])]


def band_of(distance, ground: bool) -> np.ndarray:
    """Index of each person-frame's band; for the image, ``distance`` is the box height (px)."""
    edges = np.asarray(BANDS_M if ground else BANDS_PX)
    return np.clip(np.searchsorted(edges, np.asarray(distance, np.float64), side="right") - 1, 0, len(edges) - 2)


@dataclass
class Comparison:
    """One heading against one reference on the person-frames both have: errors, references, distances."""

    name: str
    errors: np.ndarray
    refs: np.ndarray
    distance: np.ndarray

    @classmethod
    def build(cls, name: str, headings: dict, refs: dict, distance: dict) -> Comparison:
        keys = [k for k in refs if k in headings and np.isfinite(headings[k]) and np.isfinite(refs[k])]
        h = np.array([headings[k] for k in keys], np.float64)
        r = np.array([refs[k] for k in keys], np.float64)
        return cls(name, wrapped(h, r), r, np.array([distance[k] for k in keys], np.float64))


HEADER = "| comparison | split | n | MAE | median | within 22.5 | within 45 | flips |"


def table(comparisons: list[Comparison], ground: bool) -> str:
    """Markdown: one row per comparison (all), then its bands and sectors."""
    rows = [HEADER, "|" + "---|" * 8]
    labels = band_labels(ground)
    for c in comparisons:
        rows.append(_row(c.name, "all", Figures.of(c.errors)))
        bands = band_of(c.distance, ground)
        for i, label in enumerate(labels):
            rows.append(_row("", label, Figures.of(c.errors[bands == i])))
        sectors = sector_of(c.refs)
        for i, (label, lo, hi) in enumerate(SECTORS):
            rows.append(_row("", f"seen from {label} ({lo:g}-{hi:g})", Figures.of(c.errors[sectors == i])))
    return "\n".join(rows)


def _row(name: str, split: str, fig: Figures) -> str:
    return "| " + " | ".join([name, split, *fig.cells()]) + " |"


def plot(comparisons: list[Comparison], path, title: str) -> None:
    """Left: the share of person-frames within each error (cumulative), one line per comparison; right: MAE per
    "seen from" sector."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    xs = np.arange(0, 181)
    width = 0.8 / max(1, len(comparisons))
    for j, c in enumerate(comparisons):
        e = np.abs(c.errors)
        if not len(e):
            continue
        ax1.plot(xs, [np.mean(e <= x) for x in xs], label=f"{c.name} (MAE {e.mean():.1f}, n {len(e)})")
        sectors = sector_of(c.refs)
        maes = [np.abs(c.errors[sectors == i]).mean() if np.any(sectors == i) else np.nan for i in range(4)]
        ax2.bar(np.arange(4) + (j - (len(comparisons) - 1) / 2) * width, maes, width, label=c.name)
    ax1.plot(xs, xs / 180.0, "k:", label="chance (MAE 90)")
    ax1.set(xlabel="|heading - reference| (deg)", ylabel="share of person-frames within", xlim=(0, 180), ylim=(0, 1))
    ax1.legend(fontsize=7, loc="lower right")
    ax2.set_xticks(range(4), [f"{s[0]}\n{s[1]:g}-{s[2]:g}" for s in SECTORS])
    ax2.set(xlabel="seen from (reference heading)", ylabel="MAE (deg)", ylim=(0, 215))
    ax2.axhline(90, color="k", ls=":", lw=1)
    ax2.legend(fontsize=6, loc="upper center", ncol=3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
