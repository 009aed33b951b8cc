"""Parameter and multiply-accumulate (MAC) counts of Part-HOE per branch, for one 256x192 crop.

MACs are counted with forward hooks on every Linear / Conv2d / ConvTranspose2d, plus the two attention
matrix products per block (q k^T and attn v), which module hooks cannot see. Norms, activations, softmax
and pooling are not counted (the ViTPose / fvcore convention in which the paper quotes 5.62 "GFLOPs").
``python -m export.complexity`` prints the table.
"""
from __future__ import annotations

import torch
from torch import nn

from export.model import Attention, PartHOE, part_hoe
from runtime.contract import CONFIDENCE, HEATMAPS, INPUT_HW, ORIENTATION
from runtime.errors import CommandParser, guarded_main

BRANCHES = ("backbone", ORIENTATION, CONFIDENCE, HEATMAPS)  # one per ONNX output, plus the shared backbone


def branch_of(name: str) -> str:
    if not name.startswith("decoder."):
        return "backbone"
    part = name.split(".")[1]
    if part in ("fc_norm", "hoe_head"):
        return ORIENTATION
    if "conf" in part:  # conv_for_conf1/2, conf_bn1/2, conf_head
        return CONFIDENCE
    return HEATMAPS


def count_parameters(model: PartHOE) -> dict[str, int]:
    counts = dict.fromkeys(BRANCHES, 0)
    for name, p in model.named_parameters():
        counts[branch_of(name)] += p.numel()
    counts["total"] = sum(counts[b] for b in BRANCHES)
    return counts


def count_macs(model: PartHOE) -> dict[str, int]:
    counts = dict.fromkeys(BRANCHES, 0)
    hooks = []

    def hook_for(name: str):
        def hook(mod: nn.Module, inputs, output):
            if isinstance(mod, nn.Linear):
                macs = output.numel() * mod.in_features
            elif isinstance(mod, nn.Conv2d):
                kh, kw = mod.kernel_size
                macs = output.numel() * (mod.in_channels // mod.groups) * kh * kw
            elif isinstance(mod, nn.ConvTranspose2d):
                kh, kw = mod.kernel_size  # every input pixel scatters into out_channels x k x k outputs
                macs = inputs[0].numel() * mod.out_channels * kh * kw
            elif isinstance(mod, Attention):
                b, n, c = inputs[0].shape
                macs = 2 * b * n * n * c  # q k^T and attn v
            else:
                return
            counts[branch_of(name)] += int(macs)
        return hook

    for name, mod in model.named_modules():
        if isinstance(mod, (nn.Linear, nn.Conv2d, nn.ConvTranspose2d, Attention)):
            hooks.append(mod.register_forward_hook(hook_for(name)))
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            model(torch.zeros(1, 3, *INPUT_HW))
    finally:
        for h in hooks:
            h.remove()
        model.train(was_training)
    counts["total"] = sum(counts[b] for b in BRANCHES)
    return counts


def main(argv=None) -> int:
    CommandParser(prog="python -m export.complexity", description=__doc__.split("\n\n")[0]).parse_args(argv)
    model = part_hoe("vits")
    params, macs = count_parameters(model), count_macs(model)
    print(f"{'branch':<12} {'params':>12} {'GMAC':>8}")
    for b in (*BRANCHES, "total"):
        print(f"{b:<12} {params[b]:>12,} {macs[b] / 1e9:>8.4f}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(guarded_main(main))
