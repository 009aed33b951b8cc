"""Constant-velocity Kalman filters on person boxes, one row per track, all tracks in one set of arrays.

The maths is ByteTrack's (DeepSORT's) box filter, the one ``filterpy.kalman.KalmanFilter`` ran per track
here before: state ``x = (cx, cy, a, h, vcx, vcy, va, vh)`` with ``a = w / h``, one step per frame,
measurement ``z = (cx, cy, a, h)``, ``F = [[I4, I4], [0, I4]]``, ``H = [I4, 0]``. Standard deviations
scale with the box height so one setting serves near and far people (h: the state's height, at least 1):

- at birth: position 2h/20 (a: 1e-2), velocity 10h/160 (a: 1e-5), velocity 0;
- process noise Q: position h/20 (a: 1e-2), velocity h/160 (a: 1e-5), from the height before the step;
- measurement noise R: h/20 for cx, cy, h and 0.1 for a, from the predicted height.

Predict: ``x = F x``, ``P = F P F^T + Q``. Update: ``S = H P H^T + R``, ``K = P H^T S^-1``,
``x = x + K (z - H x)``, ``P = P - K S K^T`` (ByteTrack's form; filterpy's Joseph form is the same value
for this optimal gain, up to rounding). The loops over tracks are batched numpy (``matmul``,
``linalg.solve`` on stacks of 4 x 4 systems), since per-track filterpy objects cost their Python overhead
once per track and frame (tracker time: ``bench/README.md``, tracking section).
"""
from __future__ import annotations

import numpy as np

STD_POS = 1.0 / 20.0  # ByteTrack _std_weight_position
STD_VEL = 1.0 / 160.0  # ByteTrack _std_weight_velocity
_F = np.eye(8)
_F[:4, 4:] = np.eye(4)
_POS_W = np.array([STD_POS, STD_POS, 0.0, STD_POS])  # times h (a: fixed below)
_VEL_W = np.array([STD_VEL, STD_VEL, 0.0, STD_VEL])


def box_to_xyah(boxes) -> np.ndarray:
    """(N, 4) xyxy -> (N, 4) centre x, centre y, aspect w / h, height."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    h = b[:, 3] - b[:, 1]
    return np.stack([0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3]), (b[:, 2] - b[:, 0]) / h, h], axis=1)


def xyah_to_box(xyah) -> np.ndarray:
    """(N, >= 4) states -> (N, 4) float32 xyxy; height at least 1 px and aspect at least 1e-3, so a long
    coast never gives an empty or inverted box."""
    s = np.asarray(xyah, dtype=np.float64).reshape(len(xyah), -1)
    h = np.maximum(s[:, 3], 1.0)
    w = np.maximum(s[:, 2], 1e-3) * h
    return np.stack([s[:, 0] - 0.5 * w, s[:, 1] - 0.5 * h, s[:, 0] + 0.5 * w, s[:, 1] + 0.5 * h],
                    axis=1).astype(np.float32)


def _diag(std: np.ndarray) -> np.ndarray:
    """(N, k) standard deviations -> (N, k, k) diagonal covariances."""
    out = np.zeros(std.shape + (std.shape[1],))
    idx = np.arange(std.shape[1])
    out[:, idx, idx] = std * std
    return out


class BoxKalmanBank:
    """The filters of every track of one tracker: ``x`` (N, 8) states, ``P`` (N, 8, 8) covariances."""

    def __init__(self) -> None:
        self.x = np.zeros((0, 8))
        self.P = np.zeros((0, 8, 8))

    def __len__(self) -> int:
        return len(self.x)

    def add(self, boxes) -> None:
        """Append one filter per (K, 4) box, started at the box with zero velocity."""
        z = box_to_xyah(boxes)
        if len(z) == 0:
            return
        h = z[:, 3:4]
        std = np.concatenate([2 * _POS_W * h, 10 * _VEL_W * h], axis=1)
        std[:, 2], std[:, 6] = 1e-2, 1e-5
        self.x = np.concatenate([self.x, np.concatenate([z, np.zeros_like(z)], axis=1)])
        self.P = np.concatenate([self.P, _diag(std)])

    def keep(self, mask) -> None:
        """Drop the rows where ``mask`` is False."""
        mask = np.asarray(mask, dtype=bool)
        self.x, self.P = self.x[mask], self.P[mask]

    def predict(self) -> None:
        """One constant-velocity step of every filter."""
        if len(self.x) == 0:
            return
        h = np.maximum(self.x[:, 3:4], 1.0)
        std = np.concatenate([_POS_W * h, _VEL_W * h], axis=1)
        std[:, 2], std[:, 6] = 1e-2, 1e-5
        self.x = self.x @ _F.T
        self.P = _F @ self.P @ _F.T + _diag(std)

    def update(self, rows, boxes) -> None:
        """Correct the filters ``rows`` with the measured (len(rows), 4) xyxy boxes."""
        rows = np.asarray(rows, dtype=np.int64)
        if len(rows) == 0:
            return
        x, P = self.x[rows], self.P[rows]
        h = np.maximum(x[:, 3:4], 1.0)
        r_std = np.concatenate([STD_POS * h, STD_POS * h, np.full_like(h, 0.1), STD_POS * h], axis=1)
        S = P[:, :4, :4] + _diag(r_std)
        gain_t = np.linalg.solve(S, P[:, :4, :])  # (n, 4, 8) = S^-1 H P = K^T (S and P symmetric)
        K = np.transpose(gain_t, (0, 2, 1))
        y = box_to_xyah(boxes) - x[:, :4]
        self.x[rows] = x + np.einsum("nij,nj->ni", K, y)
        self.P[rows] = P - K @ S @ gain_t

    def boxes(self) -> np.ndarray:
        """(N, 4) float32 xyxy of the current states."""
        return xyah_to_box(self.x) if len(self.x) else np.zeros((0, 4), np.float32)
