"""Person boxes for a static-camera video by background subtraction, in the ``hoe-infer --boxes`` format.

    python -m bench.bg_boxes --video vtest.avi --output boxes.jsonl

A stand-in for a person detector where no trained one is at hand (no network, no weights): it finds
moving blobs, not persons, so it only suits a fixed camera watching walkers. Steps:
1. prime an OpenCV MOG2 background model on frames sampled across the whole video (people move, so the
   background dominates every pixel's history), so the first frames do not come out all foreground;
2. per frame: MOG2 foreground at a slow learning rate, shadows (MOG2 value 127) dropped;
3. morphology: an opening removes speckle, a closing with a tall kernel joins a person's head, body and
   legs, which subtraction often splits;
4. external contours -> bounding boxes, kept when area >= ``--min-area`` px, height >= ``--min-height`` px
   and height / width within [``--min-aspect``, ``--max-aspect``] (standing people are taller than wide);
5. score = min(1, foreground fraction of the box / 0.45): a person fills about half of their box, so a
   solid blob scores 1 and a sparse one (noise, a reflection) scores lower, which the tracker's
   two-stage association treats as a weak detection.
Every frame gets a line (an empty list when nothing moves), one JSON object per line:
``{"frame": i, "boxes": [[x1, y1, x2, y2, score], ...]}`` with inclusive-exclusive pixel corners.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import cv2
import numpy as np

from runtime.errors import HoeError
from runtime.video import check_output_path, open_source

FULL_FILL = 0.45  # foreground fraction of a box that counts as a solid person blob (score 1)


def prime_background(path, subtractor, samples: int) -> int:
    """Feed ``samples`` frames spread over the video to the subtractor. Returns how many were used."""
    cap = cv2.VideoCapture(str(path))
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    used = 0
    if count > 0:
        for idx in np.linspace(0, count - 1, num=min(samples, count)).astype(int):
            cap.set(cv2.CAP_PROP_POS_FRAMES, int(idx))
            ok, frame = cap.read()
            if ok:
                subtractor.apply(frame, learningRate=-1)
                used += 1
    cap.release()
    return used


def blob_boxes(mask: np.ndarray, min_area: float, min_height: float, min_aspect: float,
               max_aspect: float) -> list[list[float]]:
    """Boxes [x1, y1, x2, y2, score] of the blobs of a binary mask (0/255) that pass the filters."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        if w * h < min_area or h < min_height or not (min_aspect <= h / max(w, 1) <= max_aspect):
            continue
        fill = float(np.count_nonzero(mask[y:y + h, x:x + w])) / float(w * h)
        out.append([float(x), float(y), float(x + w), float(y + h), round(min(1.0, fill / FULL_FILL), 3)])
    out.sort(key=lambda b: -b[4])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bg_boxes", description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", required=True)
    ap.add_argument("--output", required=True, help="JSON lines for hoe-infer --boxes")
    ap.add_argument("--max-frames", type=int)
    ap.add_argument("--prime-samples", type=int, default=120, help="frames sampled to prime the background")
    ap.add_argument("--history", type=int, default=500)
    ap.add_argument("--var-threshold", type=float, default=25.0)
    ap.add_argument("--learning-rate", type=float, default=0.002)
    ap.add_argument("--min-area", type=float, default=500.0)
    ap.add_argument("--min-height", type=float, default=40.0)
    ap.add_argument("--min-aspect", type=float, default=1.1, help="minimum height / width")
    ap.add_argument("--max-aspect", type=float, default=5.0)
    args = ap.parse_args(argv)
    try:
        check_output_path(args.output, "boxes output", (args.video,))
        source = open_source(video=args.video)
    except HoeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    mog = cv2.createBackgroundSubtractorMOG2(history=args.history, varThreshold=args.var_threshold,
                                             detectShadows=True)
    primed = prime_background(args.video, mog, args.prime_samples)
    open_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    close_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 15))
    n = boxes_total = 0
    t0 = time.perf_counter()
    try:
        with source, open(args.output, "w", encoding="utf-8") as f:
            for frame in source:
                if args.max_frames is not None and n >= args.max_frames:
                    break
                fg = mog.apply(frame.image, learningRate=args.learning_rate)
                mask = np.where(fg > 200, 255, 0).astype(np.uint8)  # 127 = shadow
                mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, open_k)
                mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, close_k)
                boxes = blob_boxes(mask, args.min_area, args.min_height, args.min_aspect, args.max_aspect)
                f.write(json.dumps({"frame": frame.index, "boxes": boxes}) + "\n")
                n += 1
                boxes_total += len(boxes)
    except HoeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    dt = time.perf_counter() - t0
    print(f"bg_boxes: {n} frames, {boxes_total} boxes ({boxes_total / max(n, 1):.2f} per frame), primed on "
          f"{primed} frames, {1000 * dt / max(n, 1):.1f} ms/frame -> {args.output}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
