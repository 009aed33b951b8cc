"""Train or fine-tune Part-HOE with the paper's confidence learning, on CPU or one GPU.

    python -m export.train --data DIR [--val DIR] --out DIR [--init vitpose:PATH|parthoe:PATH|random]
                           [--config tiny|vits] [--epochs N] [--batch-size B] [--device cpu|cuda]
                           [--resume CKPT] [--freeze auto|reference|none] [--crop-policy ...] [--flip]
                           [--scale-jitter F] [--label-rounding round|floor] [--val-protocol ...]

The recipe is the reference's (spec §5), minus its bugs (spec §7):
- losses: export/losses.py (L = L_hoe + L_2d + lambda * L_conf, hints on a random half of each batch,
  lambda by the budget rule, updated before each loss);
- AdamW, lr 1e-3, weight decay 0.05, betas (0.9, 0.999), constant lr (the reference's milestones lie past
  its last epoch), no clipping (``--lr-schedule cosine --warmup-steps N`` for runs from random init); only
  trainable tensors are handed to the optimiser (frozen ones never get
  a gradient, so AdamW skips them either way);
- freezing: ``freeze_like_reference`` (patch embed, pos embed, blocks 1-9, every block's FFN; for a
  shallower model blocks 1..depth-3, so the last two stay trainable) when starting from pretrained weights; ``--freeze none`` trains everything, which a random-init model needs (``auto``,
  the default, picks reference for vitpose/parthoe starts and none for random);
- ``--init random`` starts from ``export.model.init_for_scratch_training`` (trunc-normal 0.02 linears, 2D
  sin-cos position codes): without the position codes a small ViT trained for CPU-minutes never learns to
  tell image-left from image-right facing (held-out MAE ~60 deg after 1,500 steps on the synthetic proof set,
  against 16.5 deg with them);
- ``--hoe-loss ce`` swaps the MSE of the hinted prediction for DeVries & Taylor's hinted cross-entropy
  (export/losses.py), with ``--heatmap-weight 1000`` to keep the joint-heatmap MSE on its scale; on the proof
  set it is worse than the reference loss (21.6 against 16.5 deg), so it is only an option;
- the synthetic proof (export/demo.py's recipe, the paper's losses): 4,000 ``--style plain`` images, 12 epochs
  of 125 steps, ``--lr 3e-3 --lr-schedule cosine --warmup-steps 100 --flip --crop-policy full``: 339 s on 2
  cores, held-out MAE 16.6 deg (clear views 7.2, heavily occluded 29.5), mean confidence 0.87 on clear views
  and 0.55 on heavily occluded ones;
- data: export/data.py with the reference's crop policy by default; flip and scale jitter are off unless
  asked for; labels rounded to the nearest bin by default (``--label-rounding floor`` is the official one);
- mixed precision on CUDA (bf16 where supported, else fp16 with a grad scaler); on CPU, bf16 autocast when
  the CPU has native bf16 (AVX512-BF16 / AMX), else fp32; ``--amp off`` forces fp32.

Outputs in --out: ``checkpoint.pth`` after every epoch (model, optimiser, lambda, grad scaler, epoch, RNG
state, best val MAE: ``--resume`` continues exactly where it stopped), ``model_best.pth`` (a plain state
dict, the lowest val MAE, or the last epoch without --val) with ``model_best.json`` naming its config and
metrics, and ``log.jsonl`` (one line per epoch).

Validation reports the reference's orientation metrics (bench/accuracy.orientation_metrics: 5 * argmax
against the annotated angle, errors wrapped, inclusive thresholds), the mean confidence of clear and heavily
occluded samples when the annotations carry an occlusion level (the synthetic set does), and max recall at
100 % precision for the confidence and for the max probability.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from bench.accuracy import angular_error_deg, max_recall_at_full_precision, orientation_metrics
from export.annotations import load_dataset
from export.checkpoint import load_parthoe_checkpoint, load_vitpose_pretrain, read_checkpoint
from export.data import CROP_POLICIES, DataConfig, HoeDataset
from export.losses import LAMBDA_START, LambdaBudget, part_hoe_loss, sample_hint_mask
from export.model import CONFIGS, freeze_like_reference, init_for_scratch_training, part_hoe
from runtime.errors import HoeError

CLEAR_MAX_OCCLUSION = 0.05  # "clear": at most 5 % of the figure hidden
HEAVY_MIN_OCCLUSION = 0.5  # "heavily occluded": at least half of the figure hidden
LAMBDA_START_CE = 0.1  # DeVries & Taylor's start for the cross-entropy scale (the MSE's is 1e-5)
CONFIG_ALIASES = {"small": "tiny"}  # the brief's name for the CPU-sized configuration


@dataclass
class TrainConfig:
    """Everything a run depends on (saved in the checkpoint)."""

    data: str
    out: str
    val: str | None = None
    init: str = "random"
    config: str = "tiny"
    epochs: int = 10
    batch_size: int = 32
    device: str = "cpu"
    resume: str | None = None
    lr: float = 1e-3
    weight_decay: float = 0.05
    lr_schedule: str = "constant"  # the reference's; "cosine": cosine decay to 0 over the run
    warmup_steps: int = 0  # linear warm-up from lr/warmup to lr over this many optimiser steps
    freeze: str = "auto"
    crop_policy: str = "reference"
    lower_body_prob: float = 0.5
    flip: bool = False
    scale_jitter: float = 0.0
    label_rounding: str = "round"
    hoe_loss: str = "mse"  # "ce": DeVries & Taylor's hinted cross-entropy (export/losses.py)
    lambda_start: float | None = None  # None: 1e-5 for mse (the reference), 0.1 for ce (DeVries & Taylor)
    heatmap_weight: float = 1.0  # weight of L_2d (1 in the reference)
    val_protocol: str = "reference"
    workers: int = 0
    seed: int = 0
    amp: str = "auto"
    max_steps: int | None = None  # stop after this many optimiser steps in total (smoke tests)
    threads: int | None = None  # torch CPU threads (1 is much faster on a CPU shared with other work)
    model_overrides: dict = field(default_factory=dict)  # e.g. a smaller test model
    progress: bool = True


@dataclass
class EpochResult:
    epoch: int
    steps: int
    train_loss: float
    l_hoe: float
    l_2d: float
    l_conf: float
    lam: float
    seconds: float
    val: dict | None = None


@dataclass
class TrainResult:
    epochs: list[EpochResult]
    step_losses: list[float]  # total loss of every optimiser step of this invocation
    best_mae: float | None
    out: Path


class ProgressLine:
    """A plain one-line progress display on stderr, redrawn at most every 0.25 s."""

    def __init__(self, total: int, label: str, enabled: bool = True, width: int = 24):
        self.total, self.label, self.enabled, self.width = total, label, enabled, width
        self.start = time.perf_counter()
        self.last = -1.0
        self.text = ""

    def update(self, done: int, text: str | None = None, force: bool = False) -> None:
        """Redraw with ``done`` items finished; ``text`` replaces the status text (None keeps the last)."""
        if not self.enabled:
            return
        if text is not None:
            self.text = text
        now = time.perf_counter()
        if not force and now - self.last < 0.25 and done < self.total:
            return
        self.last = now
        frac = done / self.total if self.total else 1.0
        elapsed = now - self.start
        eta = elapsed / max(frac, 1e-9) - elapsed if done else 0.0
        bar = "#" * int(round(frac * self.width))
        sys.stderr.write(f"\r{self.label} [{bar:<{self.width}}] {done}/{self.total} {self.text} "
                         f"{elapsed:5.0f}s eta {eta:4.0f}s ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def resolve_config_name(name: str) -> str:
    name = CONFIG_ALIASES.get(name, name)
    if name not in CONFIGS:
        raise HoeError(f"unknown model config {name!r}; choose one of {', '.join(sorted(CONFIGS))} (or 'small')")
    return name


def pick_device(name: str) -> torch.device:
    if name == "cuda":
        if not torch.cuda.is_available():
            raise HoeError("--device cuda, but this PyTorch has no usable CUDA device; use --device cpu")
        return torch.device("cuda")
    if name != "cpu":
        raise HoeError(f"unknown device {name!r}; use cpu or cuda")
    return torch.device("cpu")


def cpu_has_native_bf16() -> bool:
    """True on CPUs with bf16 arithmetic (AVX512-BF16 or AMX), where CPU autocast bf16 runs ~1.8x faster
    than fp32 for the tiny config (measured on this project's 2-core Xeon)."""
    try:
        return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    except AttributeError:  # private helpers: absent in other torch versions -> stay fp32
        return False


def amp_dtype(cfg: TrainConfig, device: torch.device) -> torch.dtype | None:
    """None = fp32. CUDA: bf16 when the GPU has it, else fp16 + grad scaler. CPU: bf16 autocast when the CPU
    has native bf16 ("auto") or when asked for ("bf16"); fp16 is CUDA-only."""
    if cfg.amp == "off":
        return None
    if device.type != "cuda":
        if cfg.amp == "fp16":
            raise HoeError("--amp fp16 needs --device cuda (use --amp bf16 or off on a CPU)")
        if cfg.amp == "bf16" or (cfg.amp == "auto" and cpu_has_native_bf16()):
            return torch.bfloat16
        return None
    if cfg.amp == "bf16" or (cfg.amp == "auto" and torch.cuda.is_bf16_supported()):
        return torch.bfloat16
    return torch.float16


def lr_factor(step: int, total_steps: int, schedule: str, warmup_steps: int) -> float:
    """Multiplier of the base lr at optimiser step ``step`` (0-based) of ``total_steps``: linear warm-up
    ((step + 1) / warmup), then constant or a cosine from 1 down to 0 at ``total_steps``."""
    f = min(1.0, (step + 1) / warmup_steps) if warmup_steps > 0 else 1.0
    if schedule == "cosine":
        t = min(max(step - warmup_steps, 0) / max(total_steps - warmup_steps, 1), 1.0)
        f *= 0.5 * (1.0 + math.cos(math.pi * t))
    elif schedule != "constant":
        raise HoeError(f"--lr-schedule must be constant or cosine, got {schedule!r}")
    return f


def build_model(cfg: TrainConfig, load_init: bool = True):
    """The model, its starting weights and freezing. Returns (model, config name, description of the init).
    ``load_init=False`` skips reading the --init file (a resume loads its own weights)."""
    name = resolve_config_name(cfg.config)
    model = part_hoe(name, **cfg.model_overrides)
    kind, _, path = cfg.init.partition(":")
    if kind == "random" and not path:
        init_for_scratch_training(model)
        what = "random init (trunc-normal linears, 2D sin-cos position codes)"
    elif kind in ("vitpose", "parthoe") and path and not load_init:
        what = f"{cfg.init} (weights from the resumed checkpoint)"
    elif kind == "vitpose" and path:
        report = load_vitpose_pretrain(model, path)
        what = f"ViTPose pretrain {path} ({len(report.loaded)} tensors loaded, {len(report.fresh)} fresh)"
    elif kind == "parthoe" and path:
        what = f"Part-HOE checkpoint {path} ({load_parthoe_checkpoint(model, path)})"
    else:
        raise HoeError(f"--init must be random, vitpose:PATH or parthoe:PATH, got {cfg.init!r}")
    freeze = cfg.freeze
    if freeze == "auto":
        freeze = "none" if kind == "random" else "reference"
    if freeze == "reference":
        # the reference freezes blocks 1..9 of 12, leaving the last two trainable; a shallower model keeps
        # that shape (blocks 1..depth-3 frozen), which is exactly frozen_stages 9 for the official depth
        freeze_like_reference(model, frozen_stages=max(0, len(model.blocks) - 3))
    elif freeze != "none":
        raise HoeError(f"--freeze must be auto, reference or none, got {cfg.freeze!r}")
    return model, name, f"{what}, freeze {freeze}"


def load_split(root: str, split: str):
    samples = load_dataset(root, split)
    if not samples:
        raise HoeError(f"{root} holds no annotated samples for split {split!r}")
    return samples


def _loader(ds: HoeDataset, batch_size: int, shuffle_seed: int | None, workers: int, pin: bool,
            drop_last: bool) -> DataLoader:
    """Batches in an order fixed by ``shuffle_seed`` (None: in order). The loader always gets its own
    generator, so it never draws from the global RNG (whose state the checkpoint saves)."""
    gen = torch.Generator().manual_seed(0 if shuffle_seed is None else shuffle_seed)
    return DataLoader(ds, batch_size=batch_size, shuffle=shuffle_seed is not None, generator=gen,
                      num_workers=workers, pin_memory=pin, drop_last=drop_last,
                      persistent_workers=False)


def _rng_state(device: torch.device) -> dict:
    state = {"torch": torch.get_rng_state()}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state()
    return state


def _set_rng_state(state: dict, device: torch.device) -> None:
    torch.set_rng_state(state["torch"])
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"])


@torch.no_grad()
def validate(model, loader: DataLoader, samples, device: torch.device, dtype: torch.dtype | None,
             progress: bool = True) -> dict:
    """Orientation metrics (5 * argmax vs the annotated angle) and confidence quality on a split."""
    model.eval()
    gt, pred, conf, maxp, occ, idx = [], [], [], [], [], []
    bar = ProgressLine(len(loader.dataset), "  validating", progress)
    done = 0
    for batch in loader:
        images = batch["image"].to(device, non_blocking=True)
        with torch.autocast(device.type, dtype=dtype, enabled=dtype is not None):
            _, logits, c = model.forward_logits(images)
        probs = torch.softmax(logits.float(), dim=1)
        pred.append((probs.argmax(dim=1) * (360.0 / probs.shape[1])).cpu().numpy())
        maxp.append(probs.max(dim=1).values.cpu().numpy())
        conf.append(c.float().reshape(-1).cpu().numpy())
        gt.append(batch["deg"].numpy())
        occ.append(batch["occlusion"].numpy())
        idx.append(batch["index"].numpy())
        done += len(images)
        bar.update(done)
    bar.close()
    gt, pred, conf, maxp = (np.concatenate(v).astype(np.float64) for v in (gt, pred, conf, maxp))
    occ, idx = np.concatenate(occ), np.concatenate(idx)
    err = angular_error_deg(pred, gt)
    out = orientation_metrics(pred, gt)
    out["mean_confidence"] = float(conf.mean())
    out["max_recall_at_full_precision"] = {"confidence": max_recall_at_full_precision(conf, err),
                                           "max_prob": max_recall_at_full_precision(maxp, err)}
    known = np.isfinite(occ)
    if known.any():
        groups = {"clear": known & (occ <= CLEAR_MAX_OCCLUSION),
                  "occluded": known & (occ > CLEAR_MAX_OCCLUSION) & (occ < HEAVY_MIN_OCCLUSION),
                  "heavy": known & (occ >= HEAVY_MIN_OCCLUSION)}
        out["by_occlusion"] = {k: {"n": int(m.sum()),
                                   "mean_confidence": float(conf[m].mean()) if m.any() else None,
                                   "mae": float(err[m].mean()) if m.any() else None}
                               for k, m in groups.items()}
    views = [getattr(samples[i], "view", None) for i in idx]
    if any(v is not None for v in views):
        by_view = {}
        for v in sorted({v for v in views if v is not None}):
            m = np.array([w == v for w in views])
            by_view[v] = {"n": int(m.sum()), "mean_confidence": float(conf[m].mean()), "mae": float(err[m].mean())}
        out["by_view"] = by_view
    return out


def _atomic_save(obj, path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    tmp.replace(path)


def train(cfg: TrainConfig) -> TrainResult:
    """Run (or resume) a training; see the module docstring. Raises HoeError for user-fixable problems."""
    device = pick_device(cfg.device)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    state = None
    if cfg.resume:
        state = read_checkpoint(cfg.resume)
        for key in ("model", "optimizer", "lambda", "epoch", "rng", "train_config"):
            if key not in state:
                raise HoeError(f"{cfg.resume} is not a training checkpoint of export.train (no {key!r}); "
                               f"use --init parthoe:{cfg.resume} to start a new run from its weights")
        saved = state["train_config"]
        # the model and data recipe come from the checkpoint; the data paths, epochs, device may change
        for key in ("config", "model_overrides", "init", "freeze", "crop_policy", "lower_body_prob", "flip",
                    "scale_jitter", "label_rounding", "hoe_loss", "lambda_start", "seed", "lr", "weight_decay", "batch_size",
                    "lr_schedule", "warmup_steps", "heatmap_weight"):
            if key in saved:
                setattr(cfg, key, saved[key])
    torch.manual_seed(cfg.seed)
    if state is not None:
        model, name, what = build_model(cfg, load_init=False)
        model.load_state_dict(state["model"], strict=True)
        what = f"resumed from {cfg.resume} after epoch {state['epoch']}"
    else:
        model, name, what = build_model(cfg)
    model.to(device)
    dtype = amp_dtype(cfg, device)
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True

    data_cfg = DataConfig(crop_policy=cfg.crop_policy, lower_body_prob=cfg.lower_body_prob, flip=cfg.flip,
                          scale_jitter=cfg.scale_jitter, label_rounding=cfg.label_rounding)
    train_samples = load_split(cfg.data, "train")
    train_ds = HoeDataset(train_samples, data_cfg, train=True, seed=cfg.seed)
    val_ds = val_samples = None
    if cfg.val:
        if cfg.val_protocol not in ("full", "reference", "lower-body"):
            raise HoeError(f"--val-protocol must be full, reference or lower-body, got {cfg.val_protocol!r}")
        val_samples = load_split(cfg.val, "val")
        val_ds = HoeDataset(val_samples, DataConfig(crop_policy=cfg.val_protocol,
                                                    label_rounding=cfg.label_rounding), train=False)
    pin = device.type == "cuda"
    bs = int(cfg.batch_size)
    if bs <= 0:
        raise HoeError(f"--batch-size must be positive, got {bs}")

    trainable = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(trainable, lr=cfg.lr, betas=(0.9, 0.999), eps=1e-8,
                                  weight_decay=cfg.weight_decay)
    scaler = torch.amp.GradScaler("cuda", enabled=dtype == torch.float16)
    if cfg.hoe_loss not in ("mse", "ce"):
        raise HoeError(f"--hoe-loss must be mse or ce, got {cfg.hoe_loss!r}")
    lam = LambdaBudget(value=cfg.lambda_start if cfg.lambda_start is not None else
                       (LAMBDA_START if cfg.hoe_loss == "mse" else LAMBDA_START_CE))
    start_epoch, best_mae = 0, None
    if state is not None:
        optimizer.load_state_dict(state["optimizer"])
        lam.load_state_dict(state["lambda"])
        if state.get("scaler"):
            scaler.load_state_dict(state["scaler"])
        start_epoch = int(state["epoch"])
        best_mae = state.get("best_mae")
        _set_rng_state(state["rng"], device)

    n_train = sum(p.numel() for p in trainable)
    n_all = sum(p.numel() for p in model.parameters())
    precision = "fp32" if dtype is None else f"autocast {str(dtype).replace('torch.', '')}"
    print(f"model {name}: {n_all:,} parameters, {n_train:,} trainable; {what}; device {device}, {precision}; "
          f"{len(train_ds)} training samples" + (f", {len(val_ds)} validation samples" if val_ds else ""),
          file=sys.stderr)

    epochs: list[EpochResult] = []
    step_losses: list[float] = []
    total_steps = 0
    for epoch in range(start_epoch, cfg.epochs):
        if cfg.max_steps is not None and total_steps >= cfg.max_steps:
            break
        t0 = time.perf_counter()
        train_ds.set_epoch(epoch)
        loader = _loader(train_ds, bs, cfg.seed * 100003 + epoch, cfg.workers, pin,
                         drop_last=len(train_ds) > bs)
        model.train()
        sums = {"loss": 0.0, "l_hoe": 0.0, "l_2d": 0.0, "l_conf": 0.0}
        steps = 0
        bar = ProgressLine(len(loader), f"epoch {epoch + 1}/{cfg.epochs}", cfg.progress)
        schedule_steps = cfg.epochs * len(loader)  # the schedule spans --epochs, whatever --max-steps says
        for batch in loader:
            factor = lr_factor(epoch * len(loader) + steps, schedule_steps, cfg.lr_schedule, cfg.warmup_steps)
            for group in optimizer.param_groups:
                group["lr"] = cfg.lr * factor
            images = batch["image"].to(device, non_blocking=True)
            heat_t = batch["heatmaps"].to(device, non_blocking=True)
            weight_t = batch["target_weight"].to(device, non_blocking=True)
            label = batch["label"].to(device, non_blocking=True)
            with torch.autocast(device.type, dtype=dtype, enabled=dtype is not None):
                heatmaps, logits, conf = model.forward_logits(images)
            hints = sample_hint_mask(len(images), device=device)
            terms = part_hoe_loss(heatmaps.float(), logits.float(), conf.float(), heat_t, weight_t, label, lam,
                                  hints, hoe_loss=cfg.hoe_loss, heatmap_weight=cfg.heatmap_weight)
            if not math.isfinite(float(terms.total.detach())):
                raise HoeError(f"the loss became {float(terms.total.detach())} at epoch {epoch + 1}, step "
                               f"{steps + 1}; lower --lr or check the data")
            optimizer.zero_grad(set_to_none=True)
            scaler.scale(terms.total).backward()
            scaler.step(optimizer)
            scaler.update()
            loss = float(terms.total.detach())
            step_losses.append(loss)
            steps += 1
            total_steps += 1
            sums["loss"] += loss
            sums["l_hoe"] += terms.l_hoe
            sums["l_2d"] += terms.l_2d
            sums["l_conf"] += terms.l_conf
            bar.update(steps, f"loss {sums['loss'] / steps:.5f} hoe {sums['l_hoe'] / steps:.5f} "
                              f"2d {sums['l_2d'] / steps:.5f} -log c {sums['l_conf'] / steps:.3f} "
                              f"lambda {lam.value:.2e}")
            if cfg.max_steps is not None and total_steps >= cfg.max_steps:
                break
        bar.update(steps, force=True)
        bar.close()
        steps_done = max(steps, 1)
        result = EpochResult(epoch=epoch + 1, steps=steps, train_loss=sums["loss"] / steps_done,
                             l_hoe=sums["l_hoe"] / steps_done, l_2d=sums["l_2d"] / steps_done,
                             l_conf=sums["l_conf"] / steps_done, lam=lam.value,
                             seconds=time.perf_counter() - t0)
        is_best = val_ds is None
        if val_ds is not None:
            val_loader = _loader(val_ds, bs, None, cfg.workers, pin, drop_last=False)
            result.val = validate(model, val_loader, val_samples, device, dtype, cfg.progress)
            mae = result.val["mae"]
            is_best = best_mae is None or mae <= best_mae  # the reference: "<=" keeps the later epoch
            if is_best:
                best_mae = mae
            print(f"  val MAE {mae:.2f} deg, acc-22.5 {100 * result.val['acc_22_5']:.1f} %, mean confidence "
                  f"{result.val['mean_confidence']:.3f}" + _occlusion_text(result.val), file=sys.stderr)
        epochs.append(result)
        if is_best:
            _atomic_save(model.state_dict(), out / "model_best.pth")
            (out / "model_best.json").write_text(json.dumps(
                {"config": name, "model_overrides": cfg.model_overrides, "epoch": epoch + 1,
                 "val": result.val, "init": cfg.init}, indent=1))
        _atomic_save({"model": model.state_dict(), "config": name, "optimizer": optimizer.state_dict(),
                      "lambda": lam.state_dict(), "scaler": scaler.state_dict() if scaler.is_enabled() else None,
                      "epoch": epoch + 1, "best_mae": best_mae, "rng": _rng_state(device),
                      "train_config": _jsonable(asdict(cfg))}, out / "checkpoint.pth")
        with open(out / "log.jsonl", "a") as f:
            f.write(json.dumps(asdict(result)) + "\n")
    return TrainResult(epochs=epochs, step_losses=step_losses, best_mae=best_mae, out=out)


def _occlusion_text(val: dict) -> str:
    groups = val.get("by_occlusion")
    if not groups:
        return ""
    parts = [f"{k} {g['mean_confidence']:.3f} (n={g['n']})" for k, g in groups.items() if g["n"]]
    return "; confidence " + ", ".join(parts)


def _jsonable(d: dict) -> dict:
    """Only plain values, so the checkpoint loads with torch.load(weights_only=True)."""
    return {k: v for k, v in d.items() if v is None or isinstance(v, (str, int, float, bool, dict, list))}


def parse_args(argv=None) -> TrainConfig:
    p = argparse.ArgumentParser(prog="python -m export.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="training set folder (see export.annotations.find_dataset)")
    p.add_argument("--val", help="validation set folder")
    p.add_argument("--out", required=True, help="output folder for checkpoints and logs")
    p.add_argument("--init", default="random", help="random | vitpose:PATH | parthoe:PATH")
    p.add_argument("--config", default="tiny", help=f"model size: {', '.join(sorted(CONFIGS))} ('small' = tiny)")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    p.add_argument("--resume", help="checkpoint.pth of an earlier run: continue it exactly")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=0.05)
    p.add_argument("--lr-schedule", default="constant", choices=("constant", "cosine"),
                   help="constant (the reference) or cosine decay to 0 over --epochs")
    p.add_argument("--warmup-steps", type=int, default=0, help="linear lr warm-up over this many steps")
    p.add_argument("--freeze", default="auto", choices=("auto", "reference", "none"))
    p.add_argument("--crop-policy", default="reference", choices=CROP_POLICIES)
    p.add_argument("--lower-body-prob", type=float, default=0.5, help="for --crop-policy mixed")
    p.add_argument("--flip", action="store_true", help="random horizontal flip (p 0.5)")
    p.add_argument("--scale-jitter", type=float, default=0.0, help="MEBOW uses 0.35")
    p.add_argument("--label-rounding", default="round", choices=("round", "floor"),
                   help="floor = the official int(deg)//5 (a -2.5 degree bias)")
    p.add_argument("--hoe-loss", default="mse", choices=("mse", "ce"),
                   help="orientation loss on the hinted prediction: mse (the reference) or ce (DeVries & Taylor)")
    p.add_argument("--lambda-start", type=float, default=None,
                   help="first lambda of the budget rule (default 1e-5 for mse, 0.1 for ce)")
    p.add_argument("--heatmap-weight", type=float, default=1.0,
                   help="weight of the joint-heatmap loss (1 in the reference; with --hoe-loss ce about 1000 "
                        "puts it on the orientation loss's scale)")
    p.add_argument("--val-protocol", default="reference", choices=("full", "reference", "lower-body"))
    p.add_argument("--workers", type=int, default=0, help="data loader worker processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--amp", default="auto", choices=("auto", "off", "bf16", "fp16"))
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many optimiser steps")
    p.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (default: torch's choice; 1 helps on a busy shared CPU)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    return TrainConfig(data=a.data, out=a.out, val=a.val, init=a.init, config=a.config, epochs=a.epochs,
                       batch_size=a.batch_size, device=a.device, resume=a.resume, lr=a.lr,
                       lr_schedule=a.lr_schedule, warmup_steps=a.warmup_steps,
                       weight_decay=a.weight_decay, freeze=a.freeze, crop_policy=a.crop_policy,
                       lower_body_prob=a.lower_body_prob, flip=a.flip, scale_jitter=a.scale_jitter,
                       label_rounding=a.label_rounding, hoe_loss=a.hoe_loss, lambda_start=a.lambda_start,
                       heatmap_weight=a.heatmap_weight,
                       val_protocol=a.val_protocol,
                       workers=a.workers, seed=a.seed, amp=a.amp, max_steps=a.max_steps, threads=a.threads,
                       progress=not a.no_progress)


def main(argv=None) -> int:
    try:
        cfg = parse_args(argv)
        t0 = time.perf_counter()
        result = train(cfg)
        msg = f"done in {time.perf_counter() - t0:.0f}s; checkpoints in {result.out}"
        if result.best_mae is not None:
            msg += f"; best val MAE {result.best_mae:.2f} deg"
        print(msg, file=sys.stderr)
        return 0
    except HoeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
