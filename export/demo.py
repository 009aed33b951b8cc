"""The README's main job: a synthetic clip through ``hoe-infer`` with the best model available, no download.

    python -m export.demo --out out/demo        (scripts/demo.sh installs first, then runs this)

1. Model: ``models/parthoe_s.pth`` (the official checkpoint) when the user has put it there, exported once and
   cached; otherwise a small Part-HOE ("tiny" config, same architecture and input contract) trained on
   synthetic images on first use (under 6 minutes on 2 idle CPU cores: held-out MAE 16.6 deg, 7.2 deg on clear
   views) and cached under ``.cache/demo/``.
2. Clip: a figure walking, turning, spinning in place and passing behind a pillar, seen by a low robot camera
   (export/synthetic.py), with per-frame ground truth and boxes. There is no trained person detector here, so
   the clip's own boxes go in through ``--boxes`` (the path a robot with its own detector uses); with
   ``models/yolox_nano.onnx`` present the YOLOX detector is used instead.
3. ``hoe-infer`` writes ``annotated.mp4`` and ``results.jsonl``; the demo then scores the raw, gated and
   smoothed angles against the ground truth and says which model it used.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from runtime.errors import HoeError

ROOT = Path(__file__).resolve().parent.parent
OFFICIAL = ROOT / "models" / "parthoe_s.pth"
YOLOX = ROOT / "models" / "yolox_nano.onnx"
CACHE = ROOT / ".cache" / "demo"
# The synthetic recipe; bump the version when it changes so a stale cached model is not reused. It is the
# training issue's proof run, with the paper's own losses (MSE of the hinted prediction, heatmap MSE, -log c
# with the lambda budget from 1e-5): the tiny config from random init (sin-cos position codes), lr 3e-3 with
# warm-up and cosine decay, flips, bf16 autocast on CPUs that have it, on the "plain" synthetic style.
# About 6-7 minutes on 2 idle cores, first run only.
RECIPE = dict(version="tiny-synthetic-v4", style="plain", train_count=4000, val_count=300, seed=0, config="tiny",
              epochs=12, batch_size=32, freeze="none", flip=True, hoe_loss="mse", heatmap_weight=1.0, lr=3e-3,
              lr_schedule="cosine", warmup_steps=100, crop_policy="full", val_protocol="full")
# --quick: the same steps at toy size (a smoke test of the whole job; the model learns little)
QUICK_RECIPE = dict(RECIPE, version="tiny-synthetic-quick", train_count=64, val_count=16, epochs=1, batch_size=16,
                    warmup_steps=0)


def log(msg: str) -> None:
    print(f"[demo] {msg}", file=sys.stderr, flush=True)


def official_model(cache: Path) -> Path:
    from export.checkpoint import file_sha256
    from export.to_onnx import main as to_onnx

    onnx_path = cache / f"parthoe_s-{file_sha256(OFFICIAL)[:12]}.onnx"
    if not onnx_path.exists():
        log(f"exporting {OFFICIAL} -> {onnx_path}")
        if to_onnx(["--checkpoint", str(OFFICIAL), "--output", str(onnx_path)]) != 0:
            raise HoeError(f"could not export {OFFICIAL}; see the message above")
    return onnx_path


def synthetic_model(cache: Path, recipe: dict) -> Path:
    """Train (once) the tiny config on synthetic images and export it; cached by recipe version."""
    from export.synthetic import generate_dataset
    from export.to_onnx import main as to_onnx
    from export.train import main as train

    work = cache / recipe["version"]
    onnx_path = work / "model.onnx"
    if onnx_path.exists():
        return onnx_path
    data = work / "data"
    t0 = time.time()
    log(f"no official checkpoint at {OFFICIAL}: training a small Part-HOE on synthetic images "
        f"(first run only, a few minutes; cached in {work})")
    generate_dataset(data / "train", recipe["train_count"], seed=recipe["seed"], style=recipe["style"])
    generate_dataset(data / "val", recipe["val_count"], seed=recipe["seed"] + 1000, style=recipe["style"])
    args = ["--data", str(data / "train"), "--val", str(data / "val"), "--out", str(work / "run"),
            "--config", recipe["config"], "--init", "random", "--freeze", recipe["freeze"],
            "--epochs", str(recipe["epochs"]), "--batch-size", str(recipe["batch_size"]),
            "--hoe-loss", recipe["hoe_loss"], "--heatmap-weight", str(recipe["heatmap_weight"]),
            "--lr", str(recipe["lr"]), "--lr-schedule", recipe["lr_schedule"],
            "--warmup-steps", str(recipe["warmup_steps"]), "--crop-policy", recipe["crop_policy"],
            "--val-protocol", recipe["val_protocol"]]
    if recipe["flip"]:
        args.append("--flip")
    if train(args) != 0:
        raise HoeError("training the synthetic demo model failed; see the message above")
    if to_onnx(["--checkpoint", str(work / "run" / "checkpoint.pth"), "--output", str(onnx_path)]) != 0:
        raise HoeError("exporting the synthetic demo model failed; see the message above")
    (work / "recipe.json").write_text(json.dumps({**recipe, "train_s": round(time.time() - t0, 1)}, indent=1))
    return onnx_path


def _held_out_text(best_json: Path) -> str:
    """' (held-out synthetic MAE ...)' from the training run's record, or '' when there is none."""
    try:
        val = json.loads(best_json.read_text())["val"]
        text = f" (held-out synthetic images: MAE {val['mae']:.1f} deg"
        occ = val.get("by_occlusion") or {}
        if occ.get("clear", {}).get("n") and occ.get("heavy", {}).get("n"):
            text += (f"; mean confidence {occ['clear']['mean_confidence']:.2f} on clear views, "
                     f"{occ['heavy']['mean_confidence']:.2f} on heavily occluded ones")
        return text + ")"
    except (OSError, KeyError, TypeError, ValueError):
        return ""


def score(results: Path, gt_path: Path) -> dict[str, dict[str, float]]:
    """MAE of each reported angle against the clip's ground truth, over frames where the figure is visible."""
    from bench.accuracy import orientation_metrics

    gt = {g["frame"]: g for g in json.loads(gt_path.read_text())["frames"]}
    fields = ("deg", "deg_continuous", "gated_deg", "smoothed_deg")
    pairs: dict[str, tuple[list, list]] = {f: ([], []) for f in fields}
    for line in results.read_text().splitlines():
        rec = json.loads(line)
        g = gt.get(rec["frame"])
        if g is None or g["box"] is None or not rec["persons"]:
            continue
        person = rec["persons"][0]
        for f in fields:
            if person[f] is not None:
                pairs[f][0].append(person[f])
                pairs[f][1].append(g["deg"])
    return {f: orientation_metrics(np.array(p), np.array(t)) for f, (p, t) in pairs.items() if p}


def run(out: Path, cache: Path, retrain: bool = False, quick: bool = False) -> int:
    from export.synthetic import render_video
    from runtime.cli import main as hoe_infer

    out.mkdir(parents=True, exist_ok=True)
    recipe = QUICK_RECIPE if quick else RECIPE
    if OFFICIAL.exists() and not quick:
        model, which = official_model(cache), f"the official Part-HOE checkpoint {OFFICIAL}"
    else:
        if retrain:
            import shutil
            shutil.rmtree(cache / recipe["version"], ignore_errors=True)
        model = synthetic_model(cache, recipe)
        which = (f"a small Part-HOE ({recipe['config']} config) trained on synthetic images, {model}"
                 f"{_held_out_text(model.parent / 'run' / 'model_best.json')}; it knows only the synthetic "
                 f"figure: put the official parthoe_s.pth in {OFFICIAL.parent}/ for real people")
    log(f"model: {which}")
    clip_dir = out / "clip"
    video = render_video(clip_dir)
    args = ["--video", str(video), "--model", str(model), "--output-json", str(out / "results.jsonl"),
            "--output-video", str(out / "annotated.mp4")]
    args += ["--detector", str(YOLOX)] if YOLOX.exists() else ["--boxes", str(clip_dir / "boxes.jsonl")]
    rc = hoe_infer(args)
    if rc != 0:
        return rc
    metrics = score(out / "results.jsonl", clip_dir / "gt.json")
    (out / "score.json").write_text(json.dumps({"model": which, "metrics": metrics}, indent=1))
    for f, m in metrics.items():
        log(f"{f:<15} MAE {m['mae']:6.1f} deg   within 30 deg {100 * m['acc_30']:5.1f} %   ({m['n']} frames)")
    log(f"wrote {out / 'annotated.mp4'}, {out / 'results.jsonl'}, {out / 'score.json'}")
    log(f"model used: {which}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m export.demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "out" / "demo")
    p.add_argument("--cache", type=Path, default=CACHE)
    p.add_argument("--retrain", action="store_true", help="train the synthetic model again")
    p.add_argument("--quick", action="store_true", help="toy-sized training: checks the whole job in seconds")
    args = p.parse_args(argv)
    try:
        return run(args.out, args.cache, args.retrain, args.quick)
    except HoeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
