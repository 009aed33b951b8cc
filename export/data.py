"""Training / validation dataset over export.annotations samples (docs/training.md, sections Data and
Augmentation; the crop: docs/preprocessing_and_angles.md).

Each item is the reference crop of one annotated person, its 23 joint-heatmap targets and its circular
Gaussian orientation label:

- crop: runtime/hoe/crop.py's center/scale rules and warp (the same code the runtime and the evaluation use),
  chosen by ``crop_policy``:
    "reference"  the official policy: the joint-derived lower-body crop for every eligible sample, else the
                 box x 1.25 (deterministic, applied in train and val alike);
    "full"       the box x 1.25 for every sample;
    "lower-body" only eligible samples, all with the lower-body crop (ineligible ones are left out);
    "mixed"      in training, the lower-body crop with probability ``lower_body_prob`` for eligible
                 samples, else full (MEBOW-style random half-body; keeps full-body views in training);
                 outside training the same as "full".
- heatmaps: 23 x 64 x 48 (stride 4), an unnormalised Gaussian of sigma 2 in a 13 x 13 window around
  mu = int(coord / 4 + 0.5) for every labeled joint; target_weight = visibility, set to 0 when the window
  lies entirely outside the map (HRNet's generate_target, as the reference).
- label: bin = round(deg / 5) mod 72 by default, so bin b stands for [5b - 2.5, 5b + 2.5) and 5 * argmax is
  the bin centre (the paper's own definition, and what runtime decoding assumes). ``label_rounding="floor"``
  gives the official int(deg) // 5: bin b then stands for [5b, 5b + 5) while decoding still returns 5b,
  a systematic -2.5 degree bias against continuous ground truth that the official metrics hide because they
  quantise the ground truth the same way (docs/preprocessing_and_angles.md, section Labels).

Augmentations the official config claims but the code never applies, each off by default and
switchable: horizontal flip (the crop is mirrored, joints x -> 191 - x with the flip pairs swapped, bin
b -> (72 - b) mod 72, i.e. theta -> 360 - theta) and MEBOW's scale jitter s * clip(1 + 0.35 N(0,1), 0.65,
1.35). Random choices come from a generator seeded by (seed, epoch, index), so an epoch is reproducible
whatever the worker layout, and a resumed run sees the same augmentations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from export.annotations import Sample, sample_center_scale
from export.losses import orientation_label
from runtime.contract import BIN_WIDTH_DEG, HEATMAP_HW, INPUT_HW, LABEL_ROUNDINGS, NUM_BINS, NUM_JOINTS
from runtime.errors import HoeError
from runtime.hoe.crop import Normalizer, center_scale_from_xywh, lower_body_center_scale, warp_crops
from runtime.io.sources import read_image

FEAT_STRIDE = INPUT_HW[1] // HEATMAP_HW[1]  # 4
HEATMAP_SIGMA = 2.0
FLIP_PAIRS = ((1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16), (17, 20), (18, 21), (19, 22))
CROP_POLICIES = ("reference", "full", "lower-body", "mixed")


def flip_permutation(num_joints: int = NUM_JOINTS) -> np.ndarray:
    """Index map: joint i of a mirrored person is joint perm[i] of the original."""
    perm = np.arange(num_joints)
    for a, b in FLIP_PAIRS:
        perm[a], perm[b] = b, a
    return perm


def flip_bin(label_bin: int, num_bins: int = NUM_BINS) -> int:
    """Orientation bin of the mirrored image: b -> (72 - b) mod 72 (theta -> 360 - theta)."""
    return (num_bins - int(label_bin)) % num_bins


def degrees_to_bin(deg: float, rounding: str = "round") -> int:
    """round: floor(deg / 5 + 0.5) mod 72 (bin centred on 5b). floor: the official int(deg) // 5."""
    if rounding == "round":
        return int(math.floor(float(deg) / BIN_WIDTH_DEG + 0.5)) % NUM_BINS
    if rounding == "floor":
        return (int(deg) // int(BIN_WIDTH_DEG)) % NUM_BINS
    raise ValueError(f"label rounding must be 'round' or 'floor', got {rounding!r}")


def heatmap_targets(joints_crop: np.ndarray, visible: np.ndarray, sigma: float = HEATMAP_SIGMA,
                    heatmap_hw: tuple[int, int] = HEATMAP_HW, stride: int = FEAT_STRIDE):
    """HRNet's generate_target: (J, H, W) float32 heatmaps and (J, 1) float32 weights.

    joints_crop: (J, 2) crop-pixel coordinates; visible: (J,) 0/1.
    """
    hm_h, hm_w = heatmap_hw
    num = len(joints_crop)
    target = np.zeros((num, hm_h, hm_w), dtype=np.float32)
    weight = np.asarray(visible, dtype=np.float32).reshape(num, 1).copy()
    radius = int(sigma * 3)
    size = 2 * radius + 1
    x = np.arange(size, dtype=np.float32)
    g = np.exp(-((x[None, :] - radius) ** 2 + (x[:, None] - radius) ** 2) / (2 * sigma ** 2))
    for j in range(num):
        if weight[j, 0] <= 0:
            continue
        mu_x = int(joints_crop[j, 0] / stride + 0.5)  # int() truncates toward zero, as the reference
        mu_y = int(joints_crop[j, 1] / stride + 0.5)
        ul = (mu_x - radius, mu_y - radius)
        br = (mu_x + radius + 1, mu_y + radius + 1)
        if ul[0] >= hm_w or ul[1] >= hm_h or br[0] < 0 or br[1] < 0:
            weight[j, 0] = 0.0
            continue
        gx = (max(0, -ul[0]), min(br[0], hm_w) - ul[0])
        gy = (max(0, -ul[1]), min(br[1], hm_h) - ul[1])
        ix = (max(0, ul[0]), min(br[0], hm_w))
        iy = (max(0, ul[1]), min(br[1], hm_h))
        target[j, iy[0]:iy[1], ix[0]:ix[1]] = g[gy[0]:gy[1], gx[0]:gx[1]]
    return target, weight


@dataclass
class DataConfig:
    """What the dataset does to each sample. Defaults: the reference's policy with rounded labels."""

    crop_policy: str = "reference"
    lower_body_prob: float = 0.5  # "mixed" only
    flip: bool = False
    flip_prob: float = 0.5
    scale_jitter: float = 0.0  # MEBOW uses 0.35
    label_rounding: str = "round"
    heatmap_sigma: float = HEATMAP_SIGMA

    def __post_init__(self) -> None:
        if self.crop_policy not in CROP_POLICIES:
            raise HoeError(f"unknown crop policy {self.crop_policy!r}; use one of {', '.join(CROP_POLICIES)}")
        if self.label_rounding not in LABEL_ROUNDINGS:
            raise HoeError(f"label rounding must be 'round' or 'floor', got {self.label_rounding!r}")
        if not 0.0 <= self.scale_jitter < 1.0:
            raise HoeError(f"scale jitter must be in [0, 1), got {self.scale_jitter}")


class HoeDataset(Dataset):
    """Items: dict with image [3,256,192] float32 (normalised RGB), heatmaps [23,64,48], target_weight
    [23,1], label [72] (circular Gaussian), bin (int64), deg (float32, after any flip), occlusion (float32,
    NaN if unknown), lower_body (bool), flipped (bool), index (int64)."""

    def __init__(self, samples: list[Sample], config: DataConfig | None = None, train: bool = False,
                 seed: int = 0, normalizer: Normalizer | None = None):
        self.config = config or DataConfig()
        if self.config.crop_policy == "lower-body":
            samples = [s for s in samples if lower_body_center_scale(s.joints) is not None]
        if not samples:
            raise HoeError("the dataset is empty" + (" (no sample is eligible for the lower-body crop)"
                                                     if self.config.crop_policy == "lower-body" else ""))
        self.samples = samples
        self.train = train
        self.seed = int(seed)
        self.epoch = 0
        self.normalizer = normalizer or Normalizer()
        self._perm = flip_permutation()

    def __len__(self) -> int:
        return len(self.samples)

    def set_epoch(self, epoch: int) -> None:
        """Random augmentations depend on (seed, epoch, index); call once per epoch before iterating."""
        self.epoch = int(epoch)

    def _center_scale(self, s: Sample, rng: np.random.Generator):
        cfg = self.config
        if cfg.crop_policy == "mixed":
            lower = lower_body_center_scale(s.joints)
            if lower is not None and (rng.random() < cfg.lower_body_prob if self.train else False):
                return lower[0], lower[1], True
            x, y, w, h = (float(v) for v in s.bbox_xywh)
            c, sc = center_scale_from_xywh(x, y, w, h)
            return c, sc, False
        return sample_center_scale(s, cfg.crop_policy)  # "reference" | "full" | "lower-body" are protocols

    def __getitem__(self, index: int) -> dict:
        s = self.samples[index]
        cfg = self.config
        rng = np.random.default_rng([self.seed, self.epoch, int(index)])
        center, scale, lower = self._center_scale(s, rng)
        if self.train and cfg.scale_jitter > 0:
            f = cfg.scale_jitter
            scale = scale * float(np.clip(rng.standard_normal() * f + 1.0, 1.0 - f, 1.0 + f))
        flipped = bool(self.train and cfg.flip and rng.random() < cfg.flip_prob)
        image = read_image(s.image_path)
        crops, affines = warp_crops(image, [center], [scale])
        crop, m = crops[0], affines[0]
        vis = (s.joints[:, 2] > 0).astype(np.float32)
        pts = s.joints[:, :2] @ m[:, :2].T + m[:, 2]
        label_bin = degrees_to_bin(s.deg, cfg.label_rounding)
        deg = s.deg
        if flipped:
            crop = crop[:, ::-1]
            pts = pts[self._perm].copy()
            pts[:, 0] = (INPUT_HW[1] - 1) - pts[:, 0]
            vis = vis[self._perm]
            label_bin = flip_bin(label_bin)
            deg = (360.0 - deg) % 360.0
        heatmaps, weight = heatmap_targets(pts, vis, cfg.heatmap_sigma)
        img = self.normalizer(np.ascontiguousarray(crop)[None])[0]
        return {
            "image": torch.from_numpy(img),
            "heatmaps": torch.from_numpy(heatmaps),
            "target_weight": torch.from_numpy(weight),
            "label": torch.from_numpy(orientation_label(label_bin)),
            "bin": torch.tensor(label_bin, dtype=torch.int64),
            "deg": torch.tensor(deg, dtype=torch.float32),
            "occlusion": torch.tensor(float("nan") if s.occlusion is None else s.occlusion, dtype=torch.float32),
            "lower_body": torch.tensor(bool(lower)),
            "flipped": torch.tensor(flipped),
            "index": torch.tensor(int(index), dtype=torch.int64),
        }
