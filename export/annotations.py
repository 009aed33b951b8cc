"""Reader for the Part-HOE / MEBOW annotation formats (no torch: the ONNX evaluation tool imports it).

Two files describe a split (docs/training.md, section Data):
- a COCO-WholeBody keypoints JSON: ``images`` (id, file_name) and ``annotations`` (id, image_id, bbox as
  x, y, w, h, 17 body ``keypoints`` and 6 ``foot_kpts`` as flat x, y, v triplets -> 23 joints);
- an orientation JSON: an object keyed ``"<image_id>_<ann_id>"`` whose values are degrees, either a bare
  number or a dict with an ``"orientation"`` field (both forms exist in the wild). The synthetic set adds
  optional ``"occlusion"`` (fraction of the figure hidden, 0..1) and ``"view"`` fields to that dict.

One Sample per orientation key, in the orientation file's order (the reference iterates over those keys).
Visibility is clipped to {0, 1} as the reference does, so labeled-but-occluded joints (v = 1) count as
labeled. Angles are wrapped into [0, 360).

Any bad or inconsistent input raises HoeError naming the file and the first bad record, because a silently
skipped record would change the metrics without anyone noticing.

Crops (``sample_center_scale``) reuse runtime/hoe/crop.py, so training, evaluation and the runtime share one
implementation of the reference's center/scale rules (docs/preprocessing_and_angles.md, section The crop).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.contract import NUM_JOINTS
from runtime.errors import HoeError
from runtime.hoe.crop import center_scale_from_xywh, lower_body_center_scale

NUM_BODY_KEYPOINTS = 17
NUM_FOOT_KEYPOINTS = 6
PROTOCOLS = ("full", "lower-body", "reference")


@dataclass
class Sample:
    """One annotated person: the GT box, 23 joints and the body orientation in degrees (MEBOW convention)."""

    key: str  # "<image_id>_<ann_id>"
    image_path: Path
    bbox_xywh: np.ndarray  # (4,) float64 x, y, w, h in image pixels
    joints: np.ndarray  # (23, 3) float64 x, y, v with v in {0, 1}
    deg: float  # in [0, 360)
    image_id: int = -1
    ann_id: int = -1
    occlusion: float | None = None  # synthetic sets only: fraction of the figure hidden (0 = clear)
    view: str | None = None  # synthetic sets only: how the figure was framed ("full", "legs", ...)


@dataclass(frozen=True)
class DatasetFiles:
    """Where one split's files are."""

    wholebody_json: Path
    orientation_json: Path
    images_dir: Path


def find_dataset(root, split: str = "train") -> DatasetFiles:
    """Locate a split under ``root`` in one of the two supported layouts.

    - simple (what export.synthetic writes): ``root/wholebody.json``, ``root/orientation.json``,
      ``root/images/``;
    - reference: ``root/annotations/coco_wholebody_{split}_v1.0.json``, ``root/annotations/`` +
      ``merged_orientation_{split}.json`` (or MEBOW's ``{split}_hoe.json``), ``root/images/{split}2017/``.
    """
    root = Path(root)
    if not root.is_dir():
        raise HoeError(f"dataset folder {root} does not exist: pass the folder that holds the annotations")
    simple = DatasetFiles(root / "wholebody.json", root / "orientation.json", root / "images")
    if simple.wholebody_json.is_file() and simple.orientation_json.is_file():
        return simple
    ann = root / "annotations"
    wholebody = ann / f"coco_wholebody_{split}_v1.0.json"
    for name in (f"merged_orientation_{split}.json", f"{split}_hoe.json"):
        if wholebody.is_file() and (ann / name).is_file():
            return DatasetFiles(wholebody, ann / name, root / "images" / f"{split}2017")
    raise HoeError(f"no dataset found in {root}: expected wholebody.json + orientation.json + images/, or "
                   f"annotations/coco_wholebody_{split}_v1.0.json + annotations/merged_orientation_{split}.json "
                   f"+ images/{split}2017/")


def _read_json(path: Path, what: str):
    if not path.is_file():
        raise HoeError(f"{what} file {path} does not exist")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise HoeError(f"{what} file {path} is not valid JSON ({e})") from None


def _finite_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _parse_key(key: str, path: Path) -> tuple[int, int]:
    parts = key.split("_")
    if len(parts) != 2 or not all(p.strip().lstrip("-").isdigit() for p in parts):
        raise HoeError(f"{path}: key {key!r} is not of the form '<image_id>_<ann_id>'")
    return int(parts[0]), int(parts[1])


def _parse_angle(key: str, value, path: Path) -> tuple[float, float | None, str | None]:
    occlusion, view = None, None
    if isinstance(value, dict):
        if "orientation" not in value:
            raise HoeError(f"{path}: record {key!r} is a dict without an 'orientation' field")
        occ = value.get("occlusion")
        if occ is not None:
            if not _finite_number(occ):
                raise HoeError(f"{path}: record {key!r} has a non-numeric occlusion {occ!r}")
            occlusion = float(occ)
        view = value.get("view")
        value = value["orientation"]
    if not _finite_number(value):
        raise HoeError(f"{path}: record {key!r} has a non-numeric angle {value!r}; expected degrees")
    return float(value) % 360.0, occlusion, view


def _joints(ann: dict, path: Path) -> np.ndarray:
    aid = ann.get("id")
    body = ann.get("keypoints")
    foot = ann.get("foot_kpts")
    if foot is None:
        raise HoeError(f"{path}: annotation {aid} has no 'foot_kpts'; use the COCO-WholeBody file "
                       f"(coco_wholebody_*_v1.0.json), not plain COCO person keypoints")
    if not isinstance(body, list) or len(body) != 3 * NUM_BODY_KEYPOINTS:
        n = len(body) if isinstance(body, list) else type(body).__name__
        raise HoeError(f"{path}: annotation {aid} has {n} 'keypoints' values; expected "
                       f"{3 * NUM_BODY_KEYPOINTS} (17 joints x, y, v)")
    if not isinstance(foot, list) or len(foot) != 3 * NUM_FOOT_KEYPOINTS:
        n = len(foot) if isinstance(foot, list) else type(foot).__name__
        raise HoeError(f"{path}: annotation {aid} has {n} 'foot_kpts' values; expected "
                       f"{3 * NUM_FOOT_KEYPOINTS} (6 joints x, y, v)")
    values = body + foot
    if not all(_finite_number(v) for v in values):
        raise HoeError(f"{path}: annotation {aid} has a non-numeric keypoint value")
    joints = np.asarray(values, dtype=np.float64).reshape(NUM_JOINTS, 3)
    joints[:, 2] = np.clip(joints[:, 2], 0.0, 1.0)  # the reference: v in {0,1,2} -> {0,1}
    return joints


def _bbox(ann: dict, path: Path) -> np.ndarray:
    b = ann.get("bbox")
    if not isinstance(b, list) or len(b) != 4 or not all(_finite_number(v) for v in b) or b[2] <= 0 or b[3] <= 0:
        raise HoeError(f"{path}: annotation {ann.get('id')} has a bad bbox {b!r}; expected [x, y, w, h] "
                       f"with w, h > 0")
    return np.asarray(b, dtype=np.float64)


def load_samples(wholebody_json, orientation_json, images_dir, check_images: bool = True) -> list[Sample]:
    """Read one split. Returns one Sample per orientation key; raises HoeError on the first bad record.

    ``check_images`` verifies that every referenced image file exists (one stat per image).
    """
    wb_path, ori_path, img_dir = Path(wholebody_json), Path(orientation_json), Path(images_dir)
    wb = _read_json(wb_path, "COCO-WholeBody annotation")
    ori = _read_json(ori_path, "orientation")
    if not isinstance(wb, dict) or not isinstance(wb.get("images"), list) or \
            not isinstance(wb.get("annotations"), list):
        raise HoeError(f"{wb_path} is not a COCO keypoints file: expected an object with 'images' and "
                       f"'annotations' lists")
    if not isinstance(ori, dict):
        raise HoeError(f"{ori_path} is not an orientation file: expected an object keyed '<image_id>_<ann_id>'")
    if check_images and not img_dir.is_dir():
        raise HoeError(f"images folder {img_dir} does not exist")

    images: dict[int, str] = {}
    for rec in wb["images"]:
        if not isinstance(rec, dict) or not isinstance(rec.get("id"), int) or \
                not isinstance(rec.get("file_name"), str):
            raise HoeError(f"{wb_path}: image record {rec!r:.80} lacks an integer 'id' or a 'file_name'")
        images[rec["id"]] = rec["file_name"]
    anns: dict[int, dict] = {}
    for rec in wb["annotations"]:
        if not isinstance(rec, dict) or not isinstance(rec.get("id"), int) or \
                not isinstance(rec.get("image_id"), int):
            raise HoeError(f"{wb_path}: annotation record {rec!r:.80} lacks an integer 'id' or 'image_id'")
        if rec["id"] in anns:
            raise HoeError(f"{wb_path}: annotation id {rec['id']} appears twice")
        anns[rec["id"]] = rec

    samples: list[Sample] = []
    checked: set[int] = set()
    for key, value in ori.items():
        image_id, ann_id = _parse_key(key, ori_path)
        deg, occlusion, view = _parse_angle(key, value, ori_path)
        ann = anns.get(ann_id)
        if ann is None:
            raise HoeError(f"{ori_path}: key {key!r} has no annotation with id {ann_id} in {wb_path}")
        if ann["image_id"] != image_id:
            raise HoeError(f"{ori_path}: key {key!r} names image {image_id} but annotation {ann_id} belongs to "
                           f"image {ann['image_id']} in {wb_path}")
        file_name = images.get(image_id)
        if file_name is None:
            raise HoeError(f"{wb_path}: annotation {ann_id} refers to image {image_id}, which is not in 'images'")
        image_path = img_dir / file_name
        if check_images and image_id not in checked:
            if not image_path.is_file():
                raise HoeError(f"{ori_path}: key {key!r}: image file {image_path} does not exist")
            checked.add(image_id)
        samples.append(Sample(key=key, image_path=image_path, bbox_xywh=_bbox(ann, wb_path),
                              joints=_joints(ann, wb_path), deg=deg, image_id=image_id, ann_id=ann_id,
                              occlusion=occlusion, view=view))
    return samples


def load_dataset(root, split: str = "train", check_images: bool = True) -> list[Sample]:
    """``find_dataset`` + ``load_samples``."""
    files = find_dataset(root, split)
    return load_samples(files.wholebody_json, files.orientation_json, files.images_dir, check_images)


def sample_center_scale(sample: Sample, protocol: str = "full"):
    """Crop parameters of a sample under an evaluation protocol (docs/preprocessing_and_angles.md, section
    The crop).

    - ``full``: the GT box x 1.25 for every sample;
    - ``lower-body``: the reference's joint-derived lower-body crop; a sample not eligible for it returns None
      (the caller skips it);
    - ``reference``: the reference's mixed rule, lower-body when eligible, else full.

    Returns (center (2,), scale (2,), is_lower_body) or None.
    """
    if protocol not in PROTOCOLS:
        raise HoeError(f"unknown crop protocol {protocol!r}; use one of {', '.join(PROTOCOLS)}")
    if protocol != "full":
        lower = lower_body_center_scale(sample.joints)
        if lower is not None:
            return lower[0], lower[1], True
        if protocol == "lower-body":
            return None
    x, y, w, h = (float(v) for v in sample.bbox_xywh)
    center, scale = center_scale_from_xywh(x, y, w, h)
    return center, scale, False


def to_wholebody_annotation(ann_id: int, image_id: int, bbox_xywh, joints) -> dict:
    """One COCO-WholeBody annotation record from a box and 23 joints (x, y, v) (used by export.synthetic)."""
    j = np.asarray(joints, dtype=np.float64).reshape(NUM_JOINTS, 3)
    flat = [float(round(v, 2)) if i % 3 != 2 else int(v) for i, v in enumerate(j.reshape(-1))]
    n_vis = int((j[:, 2] > 0).sum())
    return {"id": int(ann_id), "image_id": int(image_id), "category_id": 1, "iscrowd": 0,
            "bbox": [float(round(v, 2)) for v in bbox_xywh],
            "area": float(round(float(bbox_xywh[2]) * float(bbox_xywh[3]), 2)),
            "keypoints": flat[:3 * NUM_BODY_KEYPOINTS], "foot_kpts": flat[3 * NUM_BODY_KEYPOINTS:],
            "num_keypoints": n_vis}
