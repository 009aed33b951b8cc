"""hoe-batch's command line: its own options, and hoe-infer's for the model, detector, camera and outputs.

hoe-infer's options are not written twice: ``build_parser`` takes each action of ``runtime.cli.build_parser()``
(the same object, so its name, type, choices, default and help stay hoe-infer's) except those that name one
input or one output (``PER_FILE``) and ``--threads`` (a task's thread count is its Ray CPUs). The output paths
become switches (``--output-video`` etc.): the batch names every output after its recording. Bag-only options
(``BAG_ONLY``) are passed to bags only, so one batch can mix videos and bags.

``infer_args`` turns the parsed options into the ``argparse.Namespace`` that ``runtime.cli.run`` takes for one
recording, and ``options_digest`` is the hash the manifest keeps: every option that can change an output, with
each model / calibration file replaced by its content hash (a moved model is the same model).
"""
from __future__ import annotations

import argparse
import copy
import hashlib
import json
from pathlib import Path

from runtime.errors import CommandParser

# hoe-infer options a batch sets itself for each recording (sources, outputs, the boxes of one file, the live
# view), or never (--quiet: the workers are always quiet; --threads: from the task's CPUs)
PER_FILE = ("help", "version", "video", "camera", "images", "bag", "boxes", "output_json", "output_video",
            "output_bag", "output_mcap", "foxglove", "quiet", "threads")
BAG_ONLY = ("topic", "camera_info_topic", "depth_topic", "depth_camera_info_topic", "odom_topic")
FILE_OPTIONS = ("model", "detector", "camera_info")  # options that name a file the workers read
NO_EFFECT = ("prefetch",)  # hoe-infer options that change how fast, not what is written
OUTPUT_SWITCHES = {"output_video": "video", "output_bag": "bag", "output_mcap": "mcap"}
DEFAULT_RETRIES = 2
DEFAULT_SHIP_LIMIT_MB = 256


def _infer_parser() -> argparse.ArgumentParser:
    from runtime.cli import build_parser

    return build_parser()


def build_parser() -> argparse.ArgumentParser:
    infer = _infer_parser()
    p = CommandParser(
        prog="hoe-batch",
        description="hoe-infer over many videos and ROS bags on a Ray cluster (or a local Ray runtime): one task "
                    "per recording, outputs in a folder that mirrors the inputs, a manifest that lets a re-run "
                    "skip what is done (docs/batch.md).")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="video files, .bag / .mcap files, ROS 2 bag folders, folders holding them (searched "
                        "recursively), or quoted globs ('rec/**/*.mcap')")
    p.add_argument("--output-dir", required=True, metavar="DIR",
                   help="the output folder: one JSON lines file per recording at the recording's path below the "
                        "inputs' common folder, and manifest.json")
    p.add_argument("--address", metavar="auto|ray://HOST:PORT|HOST:PORT",
                   help="join a running Ray cluster (auto: the one on this machine; ray://: a Ray client "
                        "server; HOST:PORT: its GCS); default: start a local Ray runtime for this run")
    p.add_argument("--num-cpus", type=int, metavar="N",
                   help="the local Ray runtime's CPUs (default: all cores); ignored with --address")
    p.add_argument("--cpus-per-task", type=int, default=1, metavar="N",
                   help="Ray CPUs per recording, and the threads of its inference engines (default 1)")
    p.add_argument("--retries", type=int, default=DEFAULT_RETRIES, metavar="N",
                   help=f"a recording whose worker died (killed, out of memory, machine lost) is run again up to N "
                        f"times, then marked failed (default {DEFAULT_RETRIES})")
    p.add_argument("--ship-limit-mb", type=float, default=DEFAULT_SHIP_LIMIT_MB, metavar="MB",
                   help="model, detector and camera files up to this size go to workers through Ray's object store "
                        "when a worker does not have them at the same path with the same content (default "
                        f"{DEFAULT_SHIP_LIMIT_MB}; 0: every worker must see the paths)")
    p.add_argument("--force", action="store_true", help="redo every recording, whatever the manifest says")
    p.add_argument("--quiet", action="store_true", help="no progress line and no closing table")
    outs = p.add_argument_group("outputs besides the JSON lines (named after each recording)")
    outs.add_argument("--output-video", action="store_true", help="an annotated video per recording (.annotated.mp4)")
    outs.add_argument("--output-bag", action="store_true",
                      help="a ROS 2 bag per recording (.hoe_bag folder; hoe-infer --output-bag)")
    outs.add_argument("--output-mcap", action="store_true",
                      help="the Foxglove channels per recording (.foxglove.mcap; hoe-infer --output-mcap)")
    groups = {}
    for action in infer._actions:  # argparse keeps no public list of a parser's actions
        if action.dest in PER_FILE:
            continue
        title = getattr(action.container, "title", None)
        title = "hoe-infer" if title in (None, "options", "optional arguments") else f"hoe-infer: {title}"
        if title not in groups:
            groups[title] = p.add_argument_group(title, "as in hoe-infer (hoe-infer --help)")
        if action.dest == "detector":  # hoe-infer's --detector|--boxes choice: a batch needs the detector
            action = copy.copy(action)
            action.required = True
        groups[title]._add_action(action)
    return p


def check_args(args: argparse.Namespace) -> None:
    """Values the parser cannot check by itself (UsageError)."""
    from runtime.errors import UsageError

    if args.cpus_per_task < 1:
        raise UsageError(f"--cpus-per-task must be >= 1, got {args.cpus_per_task}")
    if args.retries < 0:
        raise UsageError(f"--retries must be >= 0, got {args.retries}")
    if args.num_cpus is not None and args.num_cpus < 1:
        raise UsageError(f"--num-cpus must be >= 1, got {args.num_cpus}")
    if args.output_bag_images and not args.output_bag:
        raise UsageError("--output-bag-images needs --output-bag")


def output_kinds(args: argparse.Namespace) -> tuple[str, ...]:
    """The outputs of each recording: always the JSON lines, and those the switches ask for."""
    return ("json", *(kind for dest, kind in OUTPUT_SWITCHES.items() if getattr(args, dest)))


def infer_options(args: argparse.Namespace) -> dict:
    """The hoe-infer settings of the batch: {dest: value} for every hoe-infer action a batch passes on."""
    infer = _infer_parser()
    return {a.dest: getattr(args, a.dest) for a in infer._actions if a.dest not in PER_FILE}


def infer_args(options: dict, kind: str, source: str, outputs: dict[str, str], threads: int,
               files: dict[str, str] | None = None) -> argparse.Namespace:
    """The Namespace ``runtime.cli.run`` takes for one recording: ``options`` (``infer_options``), the source
    (``kind`` "video" or "bag"), the outputs {kind: path}, ``threads``, and ``files`` {dest: local path} for
    model / detector / calibration files a worker holds under another path."""
    values = {dest: None for dest in PER_FILE if dest not in ("help", "version")}
    values.update(quiet=True, output_bag_images=False)
    values.update(options)
    values.update(files or {})
    if kind != "bag":
        values.update({dest: None for dest in BAG_ONLY})
    values["bag" if kind == "bag" else "video"] = source
    values.update(output_json=outputs.get("json"), output_video=outputs.get("video"),
                  output_bag=outputs.get("bag"), output_mcap=outputs.get("mcap"), threads=threads)
    return argparse.Namespace(**values)


def file_digest(path: str | Path, chunk: int = 1 << 20) -> str:
    """sha256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def options_digest(options: dict, kinds: tuple[str, ...], file_hashes: dict[str, str]) -> str:
    """sha256 over the settings that decide a recording's outputs: the hoe-infer options (files by content,
    ``NO_EFFECT`` left out) and the set of outputs asked for."""
    settings = {k: v for k, v in options.items() if k not in NO_EFFECT}
    settings.update({k: "sha256:" + file_hashes[k] for k in FILE_OPTIONS if settings.get(k) is not None})
    text = json.dumps({"hoe-infer": settings, "outputs": sorted(kinds)}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()
