"""What a reduced-precision Part-HOE file gives up against its fp32 file, measured on the same crops.

A variant (int8, bf16, fp16) is judged by what a user sees, not by how far its raw numbers moved:

- on labelled crops (ground-truth angles): the MAE and Acc-22.5 of the official angle (5 * argmax against
  the 5-degree-floored ground truth) and of the continuous angle (against the exact ground truth), for the
  fp32 file and the variant, and the change (variant - fp32); the confidence's quality as a detector of
  reliable predictions (error <= 20 deg, runtime/metrics.py): its max recall at 100 % precision and its
  AUROC, each computed with the variant's own confidence and errors;
- on any crops (labelled or not, e.g. a real video's): how often the variant's argmax bin equals the fp32
  file's (within 0 and within 1 bin, circularly), the mean and max |confidence change|, the mean and max
  change of the continuous angle, and how many distinct confidence values the variant gives (a quantized
  sigmoid input collapses them).

``Tolerance`` is the acceptance rule a variant must meet to be recommended (README, bench/README.md section
Fidelity): it costs at most 0.5 deg MAE on each angle, its argmax is within one bin of fp32's on at least 99 %
of the crops, and its confidence's AUROC is at most 0.02 below fp32's. Being better than fp32 is not a cost.
Within one bin, not equal: a trained model's peak often spans two nearly equal bins (the labels are soft), so
the smallest perturbation moves it by one bin (5 deg, a third of the tiny model's MAE) on many crops; OpenVINO's
bf16 run of the unchanged fp32 file keeps the exact bin on only about 70 % of the crops while its MAE moves by
0.1-0.2 deg (measured: bench/README.md, section Fidelity). A move of two bins or more is what the rule counts.

``record_verdict`` writes a verdict into the file's ``fidelity`` metadata (runtime/contract/model_file.py), where
``--device auto`` reads it: a reduced-precision file is chosen on an engine only after it passed there.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.metrics import (
    angular_error_deg,
    confidence_auroc,
    max_recall_at_full_precision,
    official_gt_deg,
    orientation_metrics,
)

ANGLES = ("official", "continuous")
FLIP_DEG = 90.0  # a variant's heading this far from fp32's on a crop is a flip (front and back swapped)
CONF_MARGIN = 0.01  # confidence pairs closer than this in the fp32 file are ties for the ranking check


@dataclass
class ModelOutputs:
    """A file's outputs on N crops, decoded with the file's own bin layout."""

    probs: np.ndarray  # [N, bins] float64
    confidence: np.ndarray  # [N] float64
    deg: np.ndarray  # [N] official angle, width * argmax
    deg_continuous: np.ndarray  # [N] circular-mean angle
    bin_width_deg: float


def labelled_crops(root: str | Path, normalizer, protocol: str = "full",
                   limit: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(model inputs [N,3,256,192] float32, ground-truth angles [N]) of an annotated set (the layouts of
    export.annotations.find_dataset, e.g. a folder python -m export.synthetic wrote), cropped at the
    ground-truth box as bench.accuracy does under ``protocol``; samples the protocol skips are left out."""
    from export.annotations import load_dataset, sample_center_scale
    from runtime.errors import HoeError
    from runtime.hoe.crop import warp_crops
    from runtime.io.sources import read_image

    samples = load_dataset(root, split="val")
    images, gt = [], []
    for s in samples:
        cs = sample_center_scale(s, protocol)
        if cs is None:
            continue
        crops, _ = warp_crops(read_image(s.image_path), [cs[0]], [cs[1]])
        images.append(normalizer(crops)[0])
        gt.append(float(s.deg))
        if limit is not None and len(images) >= limit:
            break
    if not images:
        raise HoeError(f"no sample of {root} is eligible for protocol {protocol!r}")
    return np.stack(images).astype(np.float32), np.asarray(gt, np.float64)


def run_outputs(estimator, images: np.ndarray, batch_size: int = 16) -> ModelOutputs:
    """Run a ``runtime.hoe.estimator.HoeEstimator`` over ``images`` in batches and decode its outputs."""
    probs, conf = [], []
    for i in range(0, len(images), batch_size):
        out = estimator.infer(images[i:i + batch_size])
        probs.append(out.orientation.astype(np.float64))
        conf.append(out.confidence.astype(np.float64))
    p = np.concatenate(probs)
    deg, cont = estimator.decode(p)
    return ModelOutputs(p, np.concatenate(conf), deg, cont, estimator.meta.bin_width_deg)


def _circular_bin_diff(a: np.ndarray, b: np.ndarray, bins: int) -> np.ndarray:
    return np.minimum((a - b) % bins, (b - a) % bins)


def agreement(ref: ModelOutputs, var: ModelOutputs) -> dict[str, float]:
    """The variant against the fp32 file on the same crops (no labels needed; see the module docstring)."""
    bins = ref.probs.shape[1]
    diff = _circular_bin_diff(ref.probs.argmax(1), var.probs.argmax(1), bins)
    dconf = np.abs(var.confidence - ref.confidence)
    dcont = angular_error_deg(var.deg_continuous, ref.deg_continuous)
    return {"n": int(len(diff)),
            "argmax_equal": float((diff == 0).mean()), "argmax_within_1_bin": float((diff <= 1).mean()),
            "conf_change_mean": float(dconf.mean()), "conf_change_max": float(dconf.max()),
            "continuous_change_mean_deg": float(dcont.mean()), "continuous_change_max_deg": float(dcont.max()),
            "conf_distinct": int(len(np.unique(var.confidence))),
            "conf_distinct_fp32": int(len(np.unique(ref.confidence)))}


def per_crop_changes(ref: ModelOutputs, var: ModelOutputs) -> dict[str, np.ndarray]:
    """Per crop, the variant against the fp32 file: |official angle change| (degrees, circular: bins apart x
    the bin width), |continuous angle change| (degrees), confidence change (variant - fp32, signed) and flip
    (the continuous angles more than ``FLIP_DEG`` apart: front and back swapped, what a follower feels most)."""
    bins = ref.probs.shape[1]
    official = _circular_bin_diff(ref.probs.argmax(1), var.probs.argmax(1), bins) * ref.bin_width_deg
    continuous = angular_error_deg(var.deg_continuous, ref.deg_continuous)
    return {"official_deg": official.astype(np.float64), "continuous_deg": continuous,
            "confidence": var.confidence - ref.confidence, "flip": continuous > FLIP_DEG}


def discordant_pairs(ref_conf: np.ndarray, var_conf: np.ndarray, margin: float = None) -> float:
    """Of the crop pairs whose fp32 confidences differ by at least ``margin``, the fraction the variant orders
    the other way round (or ties): the confidence ranking's change. Pairs fp32 itself nearly ties are left out:
    their order means nothing to the gate (the best of the last estimates) or the ``--min-confidence`` cut."""
    margin = CONF_MARGIN if margin is None else margin
    a, b = np.asarray(ref_conf, np.float64), np.asarray(var_conf, np.float64)
    iu = np.triu_indices(len(a), 1)
    da, db = (a[:, None] - a[None, :])[iu], (b[:, None] - b[None, :])[iu]
    keep = np.abs(da) >= margin
    return float((np.sign(da[keep]) != np.sign(db[keep])).mean()) if keep.any() else 0.0


def label_free(ref: ModelOutputs, var: ModelOutputs) -> dict[str, float]:
    """The label-free check's figures on the same crops (any footage): per-crop changes summarised."""
    ch = per_crop_changes(ref, var)
    cont, off, conf = ch["continuous_deg"], ch["official_deg"], np.abs(ch["confidence"])
    return {"n": int(len(cont)), "flip_rate": float(ch["flip"].mean()),
            "continuous_mean_deg": float(cont.mean()), "continuous_p95_deg": float(np.percentile(cont, 95)),
            "official_mean_deg": float(off.mean()), "official_p95_deg": float(np.percentile(off, 95)),
            "conf_change_mean": float(conf.mean()), "conf_change_max": float(conf.max()),
            "conf_discordant": discordant_pairs(ref.confidence, var.confidence)}


def errors_deg(out: ModelOutputs, gt_deg: np.ndarray) -> dict[str, np.ndarray]:
    """Per-crop errors of both angles, as bench.accuracy counts them."""
    return {"official": angular_error_deg(out.deg, official_gt_deg(gt_deg)),
            "continuous": angular_error_deg(out.deg_continuous, gt_deg)}


def accuracy(out: ModelOutputs, gt_deg: np.ndarray) -> dict[str, dict[str, float | None]]:
    """MAE, Acc-22.5, and the confidence's max recall at 100 % precision and AUROC, per angle."""
    res = {}
    for angle, err in errors_deg(out, gt_deg).items():
        m = orientation_metrics(err, np.zeros_like(err))
        res[angle] = {"mae": m["mae"], "acc_22_5": m["acc_22_5"],
                      "recall_at_p1": max_recall_at_full_precision(out.confidence, err),
                      "auroc": confidence_auroc(out.confidence, err)}
    return res


def compare(ref: ModelOutputs, var: ModelOutputs, gt_deg: np.ndarray | None = None) -> dict:
    """``agreement`` and, with ground truth, ``accuracy`` of both files per angle: {"fp32", "variant",
    "change"} where change = variant - fp32 (None where a value is undefined)."""
    res: dict = {"agreement": agreement(ref, var), "label_free": label_free(ref, var)}
    if gt_deg is not None:
        a, b = accuracy(ref, gt_deg), accuracy(var, gt_deg)
        res["accuracy"] = {angle: {"fp32": a[angle], "variant": b[angle],
                                   "change": {k: None if a[angle][k] is None or b[angle][k] is None
                                              else b[angle][k] - a[angle][k] for k in a[angle]}}
                           for angle in ANGLES}
    return res


@dataclass(frozen=True)
class Tolerance:
    """What a variant may give up and still be recommended (see the module docstring)."""

    mae_deg: float = 0.5  # MAE cost allowed on the official and the continuous angle
    argmax_within_1_bin: float = 0.99  # least fraction of crops whose argmax is within 1 bin of fp32's
    auroc: float = 0.02  # AUROC drop of the confidence ("error <= 20 deg") allowed, on both angles

    def check(self, result: dict) -> tuple[bool, list[str]]:
        """(within tolerance, the failed conditions in words) for a ``compare`` result with ground truth."""
        failed = []
        agree, need = result["agreement"]["argmax_within_1_bin"], self.argmax_within_1_bin
        if not agree >= need:
            failed.append(f"argmax within 1 bin of fp32's on {100 * agree:.1f} % < {100 * need:g} %")
        for angle, acc in result.get("accuracy", {}).items():
            ch = acc["change"]
            if not ch["mae"] <= self.mae_deg:
                failed.append(f"{angle} MAE +{ch['mae']:.2f} deg > {self.mae_deg:g}")
            if ch["auroc"] is not None and not ch["auroc"] >= -self.auroc:
                failed.append(f"{angle} confidence AUROC {ch['auroc']:+.3f} < -{self.auroc:g}")
        return not failed, failed


@dataclass(frozen=True)
class LabelFreeTolerance:
    """What a variant may change against the fp32 file on the user's own crops, no labels needed; each number
    is what a robot following a person feels (docs/cpu_paths.md, "The label-free check")."""

    heading_mean_deg: float = 5.0  # mean |continuous heading change| at most one bin (the model's resolution)
    flip_rate: float = 0.02  # crops whose heading moves more than FLIP_DEG: front and back swapped
    conf_discordant: float = 0.01  # confidence pairs (fp32 apart by >= CONF_MARGIN) the variant orders otherwise

    def check(self, result: dict) -> tuple[bool, list[str]]:
        """(within tolerance, the failed conditions in words) for a ``compare`` result."""
        lf, failed = result["label_free"], []
        if not lf["continuous_mean_deg"] <= self.heading_mean_deg:
            failed.append(f"heading moved {lf['continuous_mean_deg']:.2f} deg on average > {self.heading_mean_deg:g}")
        if not lf["flip_rate"] <= self.flip_rate:
            failed.append(f"{100 * lf['flip_rate']:.1f} % of crops flipped > {100 * self.flip_rate:g} %")
        if not lf["conf_discordant"] <= self.conf_discordant:
            failed.append(f"confidence order changed on {100 * lf['conf_discordant']:.2f} % of pairs > "
                          f"{100 * self.conf_discordant:g} %")
        return not failed, failed


def label_free_line(result: dict, tolerance: LabelFreeTolerance = LabelFreeTolerance()) -> str:
    """One line: within the label-free tolerance or not, with the figures it was judged on."""
    ok, failed = tolerance.check(result)
    lf = result["label_free"]
    parts = [f"heading change mean {lf['continuous_mean_deg']:.2f} deg (p95 {lf['continuous_p95_deg']:.1f}; "
             f"official angle mean {lf['official_mean_deg']:.2f}, p95 {lf['official_p95_deg']:.1f})",
             f"flips {100 * lf['flip_rate']:.1f} %",
             f"confidence change mean {lf['conf_change_mean']:.4f} max {lf['conf_change_max']:.4f}, order changed on "
             f"{100 * lf['conf_discordant']:.2f} % of pairs"]
    head = "WITHIN tolerance" if ok else "OUTSIDE tolerance (" + "; ".join(failed) + ")"
    return f"{head}: " + "; ".join(parts)


def judged_device(device: str, native_bf16: bool, isa_class: str | None = None) -> str:
    """The engine a verdict stands for: OpenVINO's bf16 hint on a CPU without native bf16 runs f32; with
    ``isa_class`` the CPU class it was judged on is kept too (``cpu@avx2``): int8 kernels differ between classes
    (AVX2's u8 x s8 pair sums saturate at 16 bits, VNNI's do not), so a verdict holds for its class only."""
    engine = "openvino-f32" if device == "openvino" and not native_bf16 else device
    return f"{engine}@{isa_class}" if isa_class else engine


def record_verdict(path: str | Path, device: str, ok: bool, figures: dict | None = None) -> dict[str, str]:
    """Merge ``device=pass|fail`` into the file's ``fidelity`` metadata (other engines' verdicts are kept) and,
    with ``figures``, what it was judged on under ``fidelity_figures`` (JSON, by the same key); returns the
    file's verdicts. The file is replaced whole (written beside it, then renamed): never left half written."""
    import json

    import onnx

    from export.quantize import save_with_metadata
    from runtime.contract import FIDELITY, FIDELITY_FIGURES, format_fidelity, parse_fidelity

    path = Path(path)
    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    verdicts = parse_fidelity(props.get(FIDELITY))
    verdicts[device] = "pass" if ok else "fail"
    props[FIDELITY] = format_fidelity(verdicts)
    if figures is not None:
        try:
            table = json.loads(props.get(FIDELITY_FIGURES, "{}"))
        except ValueError:
            table = {}
        table = table if isinstance(table, dict) else {}
        table[device] = {"verdict": verdicts[device], **figures}
        props[FIDELITY_FIGURES] = json.dumps(table, sort_keys=True)
    save_with_metadata(model, props, path)
    return verdicts


def verdict_line(result: dict, tolerance: Tolerance = Tolerance()) -> str:
    """One line: within tolerance or not, with the numbers it was judged on."""
    ok, failed = tolerance.check(result)
    agree = result["agreement"]
    parts = [f"argmax within 1 bin of fp32's on {100 * agree['argmax_within_1_bin']:.1f} % (equal on "
             f"{100 * agree['argmax_equal']:.1f} %)",
             f"|confidence change| mean {agree['conf_change_mean']:.4f} max {agree['conf_change_max']:.4f}"]
    for angle, acc in result.get("accuracy", {}).items():
        f, v = acc["fp32"], acc["variant"]
        auroc = ("n/a" if f["auroc"] is None or v["auroc"] is None
                 else f"{f['auroc']:.3f} -> {v['auroc']:.3f}")
        parts.append(f"{angle} MAE {f['mae']:.2f} -> {v['mae']:.2f} deg, AUROC {auroc}")
    head = "WITHIN tolerance" if ok else "OUTSIDE tolerance (" + "; ".join(failed) + ")"
    return f"{head}: " + "; ".join(parts)
