"""The fidelity check of an export's variants against its fp32 file, on labelled crops (``--check-data``) or on
the user's own footage (``--check-video`` / ``--check-images`` / ``--check-bag``, no labels), and
``--check-only``: the same check of the variants an earlier export wrote. Used by ``python -m export.to_onnx``.

Every verdict goes into the variant's metadata (``fidelity``, with its figures in ``fidelity_figures``:
export/fidelity.py's ``record_verdict``), per engine and CPU class, where ``--device auto`` reads it. Bad input
(a variant of another model, footage without people, boxes for other footage) is refused with one line
before any verdict is written.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from runtime.errors import EXIT_CHECK_FAILED, HoeError


class FidelityCheck:
    """The fp32 file's outputs on the check crops, computed once, and each variant's verdict against them:
    on labelled crops (--check-data) by ``export.fidelity.Tolerance``, on the user's own footage
    (--check-video/--check-images/--check-bag) by ``export.fidelity.LabelFreeTolerance``."""

    def __init__(self, fp32: Path, images: np.ndarray, devices: str, gt: np.ndarray | None = None, on: str = ""):
        from export.fidelity import run_outputs
        from runtime.hoe.estimator import HoeEstimator

        self.devices = check_devices(devices)
        self.images, self.gt, self.on = images, gt, on
        self.ref = run_outputs(HoeEstimator(fp32, warn_untrained=False), self.images)
        self.failed: list[Path] = []
        self.defer = False  # True: verdicts wait for commit() (all or none written)
        self._pending: list[tuple] = []

    def commit(self) -> None:
        """Write the deferred verdicts (``defer``) into their files."""
        from export.fidelity import record_verdict
        for args in self._pending:
            record_verdict(*args)
        self._pending.clear()

    @classmethod
    def labelled(cls, fp32: Path, data: Path, limit: int, devices: str) -> FidelityCheck:
        from export.fidelity import labelled_crops
        from runtime.hoe.crop import Normalizer

        images, gt = labelled_crops(data, Normalizer(), limit=limit)
        return cls(fp32, images, devices, gt, f"{len(gt)} labelled crops")

    def judge(self, variant: Path, devices: tuple[str, ...] | None = None) -> list[str]:
        """One line per engine; each verdict and its figures are recorded in the file's metadata."""
        from export.fidelity import (
            LabelFreeTolerance,
            Tolerance,
            compare,
            judged_device,
            label_free_line,
            run_outputs,
            verdict_line,
        )
        from runtime.engine.isa import host_cpu
        from runtime.hoe.estimator import HoeEstimator

        lines = []
        for device in devices or self.devices:
            res = compare(self.ref, run_outputs(HoeEstimator(variant, device, warn_untrained=False), self.images),
                          self.gt)
            if self.gt is not None:
                ok, line, rule = Tolerance().check(res)[0], verdict_line(res), "labelled"
            else:
                ok, line, rule = LabelFreeTolerance().check(res)[0], label_free_line(res), "label-free"
            if not ok and variant not in self.failed:
                self.failed.append(variant)
            cpu = host_cpu()
            figures = {"rule": rule, "on": self.on, **{k: round(v, 5) for k, v in res["label_free"].items()}}
            self._pending.append((variant, judged_device(device, cpu.bf16, cpu.isa_class), ok, figures))
            if not self.defer:
                self.commit()
            lines.append(f"fidelity of {variant.name} on {device} against onnxruntime fp32 on {self.on}: {line}")
        return lines


def check_footage(args: argparse.Namespace):
    """The --check-video/--check-images/--check-bag footage with its people, or None (checked before the export)."""
    from export.footage import Footage

    given = [(n, v) for n, v in (("--check-video", args.check_video), ("--check-images", args.check_images),
                                  ("--check-bag", args.check_bag)) if v is not None]
    people = args.check_boxes is not None or args.detector is not None
    if not given:
        if people:
            raise HoeError("--check-boxes and --detector find the people in --check-video (or --check-images, "
                           "--check-bag); give that footage too")
        return None
    if len(given) > 1 or args.check_data is not None:
        names = [n for n, _ in given] + (["--check-data"] if args.check_data is not None else [])
        raise HoeError(f"give one check set, not {' and '.join(names)}")
    if args.check_boxes is not None and args.detector is not None:
        raise HoeError("give the people in the check footage once: --check-boxes or --detector, not both")
    if not people:
        raise HoeError(f"{given[0][0]} needs the people in it: --check-boxes B.jsonl (hoe-infer --boxes format) or "
                       "--detector D.onnx")
    for path in (given[0][1], args.check_boxes, args.detector):
        if path is not None and not path.exists():
            raise HoeError(f"check file not found: {path}")
    return Footage(video=args.check_video, images=args.check_images, bag=args.check_bag, topic=args.check_topic,
                   boxes=args.check_boxes, detector=args.detector)


def check_devices(text: str) -> tuple[str, ...]:
    """--check-device: cpu, openvino or both, comma-separated."""
    devices = tuple(d.strip() for d in text.split(",") if d.strip())
    bad = [d for d in devices if d not in ("cpu", "openvino")]
    if bad or not devices:
        raise HoeError(f"--check-device takes cpu, openvino or cpu,openvino, got {text!r}")
    return devices


def existing_variants(fp32: Path) -> list[Path]:
    """--check-only: the variants beside ``fp32`` (``NAME.<tag>.onnx``), refused with one line when one is
    another model's file (other weights, configuration, outputs or crop size) or ``fp32`` is not an fp32 file."""
    from runtime.contract import is_part_hoe
    from runtime.engine.auto import MATCH_KEYS, family, file_kind
    from runtime.engine.onnx_file import check_onnx_file, read_metadata

    if not fp32.is_file():
        raise HoeError(f"--check-only judges the files an export wrote: {fp32} not found; give the fp32 file as "
                       "--output")
    check_onnx_file(fp32, "Part-HOE model")
    ref = read_metadata(fp32)
    if not is_part_hoe(ref) or file_kind(ref) != "fp32":
        raise HoeError(f"{fp32} is not an fp32 Part-HOE file (precision {ref.get('precision', '?')}); give the "
                       "fp32 file the export wrote as --output")
    out = []
    for p in family(fp32)[1:]:
        props = read_metadata(p)
        diff = [k for k in MATCH_KEYS if props.get(k) != ref.get(k)]
        if diff:
            k = diff[0]
            raise HoeError(f"{p} is a variant of another model ({k} {props.get(k, 'missing')!r}, the fp32 file's "
                           f"{ref.get(k)!r}): re-export it from this model or move it away; nothing was judged")
        out.append(p)
    if not out:
        raise HoeError(f"no variant beside {fp32} to judge (NAME.int8.onnx, NAME.int8r.onnx, ...): export them first")
    return out


def check_only(args: argparse.Namespace) -> int:
    """--check-only: judge every variant on disk, then write every verdict (none when one file is refused)."""
    variants = existing_variants(args.output)
    footage = check_footage(args)
    if footage is None and args.check_data is None:
        raise HoeError("--check-only needs a check set: --check-video V with --check-boxes or --detector (or "
                       "--check-images, --check-bag, --check-data)")
    check_devices(args.check_device)
    if args.check_data is not None:
        check = FidelityCheck.labelled(args.output, args.check_data, args.check_limit, args.check_device)
    else:
        from export.footage import footage_crops
        images, on = footage_crops(footage, args.check_limit)
        check = FidelityCheck(args.output, images, args.check_device, on=on)
    check.defer = True
    for v in variants:
        from runtime.engine.auto import file_kind
        from runtime.engine.onnx_file import read_metadata
        gpu = file_kind(read_metadata(v)) == "fp16"
        print("\n".join(check.judge(v, devices=("cpu",) if gpu else None)))
    check.commit()
    if check.failed:
        print(f"error: {', '.join(p.name for p in check.failed)} outside the fidelity tolerance (see above); "
              f"use the fp32 file or another variant", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return 0
