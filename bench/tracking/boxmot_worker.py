"""Runs boxmot's motion-only trackers inside boxmot's own virtual environment (bench/README.md, tracking
section, has the install line); ``bench.tracking.boxmot_peers`` starts it as a subprocess. It imports only numpy and
boxmot, never ``runtime``: boxmot brings torch and opencv-python, which must not meet the runtime's
opencv-python-headless.

    /work/venvs/boxmot/bin/python bench/tracking/boxmot_worker.py IN.npz OUT.npz

IN holds ``tracker`` (bytetrack | ocsort | botsort), ``settings`` (JSON: keyword arguments for the tracker),
``n_scenes`` and, per scene s, ``dets_s`` (all detections, (N, 6): frame, x1, y1, x2, y2, score) and optionally
``settings_s`` (that scene's settings, e.g. its frame rate) and ``size_s`` (its image width, height).
OUT holds per scene ``tracks_s`` ((M, 7): frame, id, detection index within its frame, x1, y1, x2, y2 of
that detection), ``seconds`` and ``cpu_seconds`` (the summed wall and thread CPU time of the ``update`` calls)
and ``frames``.
Every tracker gets class 0 for every box and a blank frame of the scene's size (960 x 540 when not given; the
motion-only trackers read only its size); BoT-SORT's camera-motion compensation is switched off in the
settings (the frames are blank).
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np


def make(name: str, settings: dict):
    from boxmot import BotSort, ByteTrack, OcSort

    if name == "bytetrack":
        return ByteTrack(**settings)
    if name == "ocsort":
        return OcSort(**settings)
    if name == "botsort":
        return BotSort(**{"reid_weights": None, "device": "cpu", "half": False, "use_embeddings": False,
                          "use_cmc": False, **settings})
    raise SystemExit(f"unknown tracker {name}")


def main(argv) -> int:
    data = np.load(argv[1], allow_pickle=False)
    name = str(data["tracker"])
    settings = json.loads(str(data["settings"]))
    frames_per_scene = [int(v) for v in data["frames"]]
    out, seconds, cpu = {}, 0.0, 0.0
    for s in range(int(data["n_scenes"])):
        dets = data[f"dets_{s}"]
        scene_settings = json.loads(str(data[f"settings_{s}"])) if f"settings_{s}" in data else settings
        w, h = (int(v) for v in data[f"size_{s}"]) if f"size_{s}" in data else (960, 540)
        img = np.zeros((h, w, 3), np.uint8)
        trk = make(name, scene_settings)
        rows = []
        for f in range(frames_per_scene[s]):
            d = dets[dets[:, 0] == f]
            arr = np.zeros((len(d), 6), np.float32)
            arr[:, :5] = d[:, 1:6]
            t0, c0 = time.perf_counter(), time.thread_time()
            res = trk.update(arr, img)
            seconds += time.perf_counter() - t0
            cpu += time.thread_time() - c0
            for r in np.asarray(res).reshape(-1, np.asarray(res).shape[-1] if np.asarray(res).size else 8):
                j = int(r[7])
                if 0 <= j < len(d):
                    rows.append([f, int(r[4]), j, *d[j, 1:5]])
        out[f"tracks_{s}"] = np.asarray(rows, np.float64).reshape(-1, 7)
    np.savez(argv[2], seconds=seconds, cpu_seconds=cpu, frames=sum(frames_per_scene), **out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
