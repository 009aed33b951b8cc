"""boxmot's motion-only trackers as peers of ``bench.track_compare``: ByteTrack, OC-SORT and BoT-SORT (no ReID),
run in boxmot's own virtual environment through ``bench/tracking/boxmot_worker.py`` (a subprocess: boxmot
pulls torch and opencv-python, never installed next to the runtime). Install (bench/README.md):

    python3 -m venv /work/venvs/boxmot && /work/venvs/boxmot/bin/pip install torch==2.13.0 \\
        && /work/venvs/boxmot/bin/pip install --no-deps torchvision==0.28.0 \\
        && /work/venvs/boxmot/bin/pip install -c <(echo torch==2.13.0) boxmot==25.0.0

``BOXMOT_PYTHON`` (environment) names another interpreter. Settings: ``DEFAULTS`` are the defaults of
boxmot 25.0.0's tracker configs (``boxmot/configs/trackers/*.yaml``, what its ``boxmot track`` command
runs), with ``frame_rate`` set to the scene's (OC-SORT has none: its ``max_age`` is in frames); BoT-SORT
with ``use_embeddings=False`` (motion only) and ``use_cmc=False`` (the camera is fixed; the frames are
blank). ``TUNED`` changes one setting each, chosen beforehand, not swept: ByteTrack's and BoT-SORT's high
score threshold back to the official ByteTrack's 0.5 (boxmot's configs raise it to 0.6-0.63; the scenes'
scores run 0.3-0.95), OC-SORT's min_hits 3 -> 2 (3 hits are 0.3 s unreported at 10 fps; ours uses 2).
Each peer reports the detector box of the detection it matched (its ``det_ind`` column), as ours does, so
one scorer compares like with like.
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from runtime.errors import HoeError
from runtime.types import Track

WORKER = Path(__file__).with_name("boxmot_worker.py")
PYTHON = os.environ.get("BOXMOT_PYTHON", "/work/venvs/boxmot/bin/python")

DEFAULTS = {
    "bytetrack": {"min_conf": 0.1, "track_thresh": 0.6, "track_buffer": 30, "match_thresh": 0.9},
    "ocsort": {"min_conf": 0.1, "det_thresh": 0.6, "max_age": 30, "min_hits": 3, "delta_t": 3, "inertia": 0.1,
               "use_byte": False, "asso_func": "iou"},
    "botsort": {"track_high_thresh": 0.6296854875023994, "track_low_thresh": 0.1014392537025336,
                "new_track_thresh": 0.6246494191492591, "track_buffer": 40, "match_thresh": 0.7722224024589055,
                "fuse_first_associate": True, "second_match_thresh": 0.28795081514328974,
                "unconfirmed_match_thresh": 0.41148010638233784, "removed_stracks_buffer": 329},
}
FRAME_RATE = {"bytetrack", "botsort"}  # trackers with a frame_rate setting
TUNED = {  # one setting each, chosen beforehand (module docstring)
    "bytetrack": {"track_thresh": 0.5},
    "ocsort": {"min_hits": 2},
    "botsort": {"track_high_thresh": 0.5},
}
LAST_CPU_MS: dict[str, float] = {}  # thread CPU ms per update of each peer's last run (bench.track_speed)
PEERS = tuple(f"boxmot-{n}{t}" for n in DEFAULTS for t in ("", "-tuned"))


def available() -> bool:
    return Path(PYTHON).is_file()


def settings_for(name: str, fps: float) -> tuple[str, dict]:
    """(boxmot tracker, settings) of a peer name such as ``boxmot-ocsort-tuned`` at ``fps``."""
    base = name.removeprefix("boxmot-")
    tuned = base.endswith("-tuned")
    base = base.removesuffix("-tuned")
    if base not in DEFAULTS:
        raise HoeError(f"unknown boxmot peer {name!r}; choose from {', '.join(PEERS)}")
    s = {**DEFAULTS[base], **(TUNED[base] if tuned else {})}
    if base in FRAME_RATE:
        s["frame_rate"] = int(round(fps))
    return base, s


def run_peer(name: str, scenes, fps, overrides: dict | None = None,
             sizes=None) -> tuple[list[list[list[Track]]], float]:
    """Reports (per scene, per frame, Tracks) of peer ``name`` on ``scenes`` (``fps``: one rate, or one per scene;
    ``overrides``: settings over the peer's, for the sweep; ``sizes``: (width, height) per scene, 960 x 540 when
    None); and ms per frame (update only)."""
    if not available():
        raise HoeError(f"the boxmot peers need boxmot in its own environment at {PYTHON} (or BOXMOT_PYTHON); "
                       "see bench/README.md, tracking section")
    rates = [float(r) for r in fps] if np.ndim(fps) else [float(fps)] * len(scenes)
    base, settings = settings_for(name, rates[0] if rates else 10.0)
    settings.update(overrides or {})
    arrays = {"tracker": np.array(base), "settings": np.array(json.dumps(settings)),
              "n_scenes": np.array(len(scenes)), "frames": np.array([len(s.detections) for s in scenes])}
    for i, scene in enumerate(scenes):
        arrays[f"settings_{i}"] = np.array(json.dumps({**settings_for(name, rates[i])[1], **(overrides or {})}))
        arrays[f"size_{i}"] = np.array(sizes[i] if sizes is not None else (960, 540))
        rows = [np.column_stack([np.full(len(d), f), np.asarray(d.boxes, np.float64).reshape(-1, 4),
                                 np.asarray(d.scores, np.float64)]) for f, d in enumerate(scene.detections)]
        arrays[f"dets_{i}"] = np.vstack(rows) if rows else np.zeros((0, 6))
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, **arrays)
        proc = subprocess.run([PYTHON, str(WORKER), str(src), str(dst)], capture_output=True, text=True,
                              env={**os.environ, "OMP_NUM_THREADS": "1"})
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
            raise HoeError(f"boxmot worker failed for {name}: {tail[0]}")
        out = np.load(dst)
        ms = 1000.0 * float(out["seconds"]) / max(int(out["frames"]), 1)
        LAST_CPU_MS[name] = 1000.0 * float(out["cpu_seconds"]) / max(int(out["frames"]), 1)
        reports = []
        for i, scene in enumerate(scenes):
            per = [[] for _ in scene.detections]
            for f, tid, j, *_ in out[f"tracks_{i}"]:
                d = scene.detections[int(f)]
                per[int(f)].append(Track(id=int(tid), box=np.asarray(d.boxes[int(j)], np.float32),
                                         score=float(d.scores[int(j)])))
            reports.append([sorted(r, key=lambda t: t.id) for r in per])
    return reports, ms
