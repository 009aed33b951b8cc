"""The settings of a training run (``TrainConfig``) and the command-line options derived from them.

Each setting is one line: a dataclass field made by ``setting`` with its default, its help text (the
option's help), its choices and whether ``--resume`` restores it from the checkpoint (``resumed``: the model
and the data recipe, so a resumed run continues the same training; the data paths, epochs, device and the
like may change). ``build_parser`` turns the fields into argparse options (``--batch-size`` for
``batch_size``, a flag for a bool), so a new setting needs no other code to reach the command line.
"""
from __future__ import annotations

import argparse
import typing
from dataclasses import MISSING, dataclass, field, fields

from export.data import CROP_POLICIES
from export.losses import HOE_LOSSES
from export.model import CONFIGS
from runtime.contract import LABEL_ROUNDINGS
from runtime.errors import CommandParser, HoeError

VAL_PROTOCOLS = ("full", "reference", "lower-body")


def setting(default=MISSING, help: str | None = None, *, choices: tuple | None = None, resumed: bool = False,
            flag: str | None = None, cli: bool = True, factory=None):
    """A TrainConfig field and its command-line option in one line: ``help`` and ``choices`` go to argparse
    (``flag`` overrides the --option name); ``resumed`` fields are restored from the checkpoint on --resume;
    ``cli=False`` fields have no option."""
    meta = dict(help=help, choices=choices, resumed=resumed, flag=flag, cli=cli)
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(kw_only=True)
class TrainConfig:
    """Everything a run depends on (saved in the checkpoint). Resumed settings (the model and the data
    recipe) come from the checkpoint on --resume; the others (data paths, epochs, device, ...) may change.
    Choices are checked here; the other settings where they are used (export/train.py)."""

    data: str = setting(help="training set folder (see export.annotations.find_dataset)")
    val: str | None = setting(None, "validation set folder")
    out: str = setting(help="output folder for checkpoints and logs")
    init: str = setting("random", "random | vitpose:PATH | parthoe:PATH", resumed=True)
    config: str = setting("tiny", f"model size: {', '.join(sorted(CONFIGS))} ('small' = tiny)", resumed=True)
    epochs: int = setting(10, "number of epochs (the lr schedule spans them)")
    batch_size: int = setting(32, "samples per optimiser step", resumed=True)
    device: str = setting("cpu", "where to train", choices=("cpu", "cuda"))
    resume: str | None = setting(None, "checkpoint.pth of an earlier run: continue it exactly")
    lr: float = setting(1e-3, "AdamW learning rate (the reference's 1e-3)", resumed=True)
    weight_decay: float = setting(0.05, "AdamW weight decay (the reference's 0.05)", resumed=True)
    lr_schedule: str = setting("constant", "constant (the reference) or cosine decay to 0 over --epochs",
                               choices=("constant", "cosine"), resumed=True)
    warmup_steps: int = setting(0, "linear lr warm-up over this many steps", resumed=True)
    freeze: str = setting("auto", "auto: reference for vitpose/parthoe starts, none for random",
                          choices=("auto", "reference", "none"), resumed=True)
    crop_policy: str = setting("reference", "training crops (export/data.py)", choices=CROP_POLICIES, resumed=True)
    lower_body_prob: float = setting(0.5, "for --crop-policy mixed", resumed=True)
    flip: bool = setting(False, "random horizontal flip (p 0.5)", resumed=True)
    scale_jitter: float = setting(0.0, "MEBOW uses 0.35", resumed=True)
    label_rounding: str = setting("round", "floor = the official int(deg)//5 (a -2.5 degree bias)",
                                  choices=LABEL_ROUNDINGS, resumed=True)
    hoe_loss: str = setting("mse", "orientation loss on the hinted prediction: mse (the reference) or ce "
                            "(DeVries & Taylor)", choices=HOE_LOSSES, resumed=True)
    lambda_start: float | None = setting(None, "first lambda of the budget rule (default 1e-5 for mse, 0.1 for ce)",
                                         resumed=True)
    heatmap_weight: float = setting(1.0, "weight of the joint-heatmap loss (1 in the reference; with --hoe-loss "
                                    "ce about 1000 puts it on the orientation loss's scale)", resumed=True)
    val_protocol: str = setting("reference", "validation crops (bench.accuracy's protocols)", choices=VAL_PROTOCOLS)
    workers: int = setting(0, "data loader worker processes")
    seed: int = setting(0, "seed of the init, the shuffles, the hints and the augmentations", resumed=True)
    amp: str = setting("auto", "mixed precision: auto (bf16 where native), off, bf16 or fp16 (CUDA only)",
                       choices=("auto", "off", "bf16", "fp16"))
    max_steps: int | None = setting(None, "stop after this many optimiser steps")
    threads: int | None = setting(None, "torch CPU threads (default: torch's choice; 1 helps on a busy shared CPU)")
    model_overrides: dict = setting(factory=dict, resumed=True, cli=False)  # e.g. a smaller test model
    progress: bool = setting(True, "no progress line on stderr", flag="--no-progress")

    def __post_init__(self) -> None:
        for f in fields(self):
            choices, value = f.metadata.get("choices"), getattr(self, f.name)
            if choices and value not in choices:
                raise HoeError(f"{_flag(f)} must be one of {', '.join(choices)}, got {value!r}")
        if int(self.batch_size) <= 0:
            raise HoeError(f"--batch-size must be positive, got {self.batch_size}")


RESUMED_SETTINGS = tuple(f.name for f in fields(TrainConfig) if f.metadata["resumed"])


def _flag(f) -> str:
    return f.metadata.get("flag") or "--" + f.name.replace("_", "-")


def build_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """One option per TrainConfig setting, from its field: name, type, default, choices and help."""
    p = CommandParser(prog=prog, description=description)
    hints = typing.get_type_hints(TrainConfig)
    for f in fields(TrainConfig):
        if not f.metadata["cli"]:
            continue
        kind = next((t for t in typing.get_args(hints[f.name]) if t is not type(None)), hints[f.name])
        kw: dict = {"dest": f.name, "help": f.metadata["help"]}
        if kind is bool:
            kw["action"] = "store_false" if f.default else "store_true"
        elif f.default is MISSING:
            kw.update(type=kind, required=True)
        else:
            kw.update(type=kind, default=f.default, choices=f.metadata["choices"])
        p.add_argument(_flag(f), **kw)
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    return TrainConfig(**{f.name: getattr(args, f.name) for f in fields(TrainConfig) if f.metadata["cli"]})
