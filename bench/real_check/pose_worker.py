"""The pose reference's worker: BlazePose (MediaPipe's legacy ``solutions.pose``) on person crops, run by the
interpreter of its own virtual environment (``bench/real_check/setup_pose_env.sh``), never imported by the
runtime's.

    <mediapipe python> pose_worker.py IN.npz OUT.npz

IN holds ``pixels`` (uint8, every crop's RGB bytes one after the other), ``shapes`` (N, 3) and
``complexity`` (0 lite, 1 full: the landmark models the wheel ships). OUT holds ``world`` (N, 33, 4): the
33 world landmarks (x, y, z in metres, origin between the hips, x to the image right, y down, z away from the
camera) and their visibility, NaN where BlazePose found no person; ``seconds`` (wall time of the
``process`` calls) and ``version`` (mediapipe's). Each crop is processed as a still image
(``static_image_mode``: the person detector runs on every crop, no tracking between crops).
"""
import sys
import time

import numpy as np


def main(src: str, dst: str) -> int:
    import mediapipe as mp

    data = np.load(src)
    pixels, shapes = data["pixels"], data["shapes"].astype(int)
    world = np.full((len(shapes), 33, 4), np.nan, np.float32)
    spent = 0.0
    with mp.solutions.pose.Pose(static_image_mode=True, model_complexity=int(data["complexity"]),
                                enable_segmentation=False) as pose:
        start = 0
        for i, (h, w, c) in enumerate(shapes):
            img = pixels[start:start + h * w * c].reshape(h, w, c)
            start += h * w * c
            t0 = time.perf_counter()
            res = pose.process(img)
            spent += time.perf_counter() - t0
            if res.pose_world_landmarks is not None:
                world[i] = [(p.x, p.y, p.z, p.visibility) for p in res.pose_world_landmarks.landmark]
    np.savez(dst, world=world, seconds=np.array(spent), version=np.array(mp.__version__))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1], sys.argv[2]))
