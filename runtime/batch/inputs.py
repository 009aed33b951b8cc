"""What a batch reads and where it writes: the recordings its arguments name, and each one's outputs.

An argument is a file, a folder (searched recursively) or a glob (``**`` spans folders). A recording is a video
file (by extension, ``VIDEO_EXTENSIONS``), a ROS 1 ``.bag``, an ``.mcap`` file, or a ROS 2 bag folder (a folder
with a ``metadata.yaml``, taken whole and not searched inside). Anything else found in a folder is skipped; a
file named on the command line that is neither is an error.

The output tree mirrors the inputs: each argument has a root (a folder: itself; a file: its folder; a glob: the
folder before its first wildcard), the batch's root is the deepest folder all roots share, and a recording's
key is its path relative to that folder. ``/data/mon/a.mp4`` and ``/data/tue/a.mp4`` therefore become
``OUT/mon/a.mp4.jsonl`` and ``OUT/tue/a.mp4.jsonl``. The key names the recording in the manifest.
"""
from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path

from runtime.errors import HoeError

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".ts", ".wmv", ".flv")
BAG_EXTENSIONS = (".bag", ".mcap")

# output kind -> what is appended to the recording's file name (the bag output is a folder)
OUTPUT_SUFFIXES = {"json": ".jsonl", "video": ".annotated.mp4", "bag": ".hoe_bag", "mcap": ".foxglove.mcap"}
TEMP_MARK = ".part-"  # a temporary output is ".<final name>.part-<token><final suffix>" beside the final one


@dataclass(frozen=True)
class Recording:
    """One input of the batch."""

    source: str  # absolute path of the video, bag file or ROS 2 bag folder
    kind: str  # "video" or "bag"
    key: str  # its path relative to the batch's root, with "/" separators
    size: int  # bytes (a bag folder: all its files)
    mtime_ns: int  # last change (a bag folder: its newest file)


def recording_kind(path: Path) -> str | None:
    """"video", "bag" or None (not a recording this command reads)."""
    if path.is_dir():
        return "bag" if (path / "metadata.yaml").is_file() else None
    suffix = path.suffix.lower()
    if suffix in VIDEO_EXTENSIONS:
        return "video"
    if suffix in BAG_EXTENSIONS:
        return "bag"
    return None


def _walk(folder: Path) -> list[Path]:
    """Recordings under ``folder``, sorted; a ROS 2 bag folder is one recording and is not searched inside."""
    found = []
    for dirpath, dirnames, filenames in os.walk(folder):
        here = Path(dirpath)
        bags = [d for d in dirnames if (here / d / "metadata.yaml").is_file()]
        found += [here / d for d in bags]
        dirnames[:] = sorted(d for d in dirnames if d not in bags and not d.startswith("."))
        found += [here / f for f in filenames if not f.startswith(".") and recording_kind(here / f)]
    return sorted(found)


def _expand(arg: str) -> tuple[Path, list[Path]]:
    """(root, recordings) for one command-line argument."""
    if glob.has_magic(arg):
        prefix = []
        for part in Path(arg).parts:
            if glob.has_magic(part):
                break
            prefix.append(part)
        root = Path(*prefix) if prefix else Path(".")
        paths = [Path(p) for p in sorted(glob.glob(arg, recursive=True))]
        hits = []
        for p in paths:
            if recording_kind(p):
                hits.append(p)
            elif p.is_dir():
                hits += _walk(p)
        if not hits:
            raise HoeError(f"{arg} matches no video or bag: check the pattern (quote it, so the shell leaves it "
                           "to hoe-batch, for '**')")
        return root, hits
    p = Path(arg)
    if not p.exists():
        raise HoeError(f"input {arg} not found")
    if recording_kind(p):
        return p.parent, [p]
    if p.is_dir():
        hits = _walk(p)
        if not hits:
            raise HoeError(f"the folder {arg} holds no video or bag (videos: {', '.join(VIDEO_EXTENSIONS)}; bags: "
                           ".bag, .mcap, ROS 2 bag folders)")
        return p, hits
    raise HoeError(f"{arg} is neither a video ({', '.join(VIDEO_EXTENSIONS)}) nor a bag (.bag, .mcap, a ROS 2 bag "
                   "folder)")


def _stat(path: Path) -> tuple[int, int]:
    if path.is_file():
        st = path.stat()
        return st.st_size, st.st_mtime_ns
    size, mtime = 0, 0
    for f in path.rglob("*"):
        if f.is_file():
            st = f.stat()
            size, mtime = size + st.st_size, max(mtime, st.st_mtime_ns)
    return size, mtime


def find_recordings(args: list[str], out_dir: str | Path | None = None) -> list[Recording]:
    """Every recording the arguments name, each once, in key order. HoeError for an argument that names none.
    Recordings inside ``out_dir`` are left out."""
    roots, paths = [], []
    for arg in args:
        root, hits = _expand(arg)
        roots.append(Path(os.path.abspath(root)))  # absolute, links kept: every hit lies below its root
        paths += [Path(os.path.abspath(h)) for h in hits]
    out = Path(os.path.abspath(out_dir)) if out_dir is not None else None
    if out is not None:
        paths = [p for p in paths if out != p and out not in p.parents]
    if not paths:
        raise HoeError("no recordings to process (every one found lies inside the output folder)")
    base = Path(os.path.commonpath([str(r) for r in roots]))
    recordings: dict[str, Recording] = {}
    for p in dict.fromkeys(paths):  # each path once, first-seen order; below one base, keys are unique
        key = p.relative_to(base).as_posix()
        size, mtime = _stat(p)
        recordings[key] = Recording(str(p), recording_kind(p) or "video", key, size, mtime)
    return [recordings[k] for k in sorted(recordings)]


def output_paths(out_dir: str | Path, key: str, kinds: tuple[str, ...]) -> dict[str, Path]:
    """{kind: final path} of a recording's outputs."""
    base = Path(out_dir) / key
    return {k: base.with_name(base.name + OUTPUT_SUFFIXES[k]) for k in kinds}


def temp_path(final: Path, token: str) -> Path:
    """The name an output is written under until its recording is complete (hidden, same folder, same suffix:
    the writers pick the format from it)."""
    return final.with_name(f".{final.name}{TEMP_MARK}{token}{final.suffix}")


def stale_temps(final: Path) -> list[Path]:
    """Temporary outputs of ``final`` left by attempts that did not finish (any token)."""
    if not final.parent.is_dir():
        return []
    return sorted(final.parent.glob(glob.escape(f".{final.name}{TEMP_MARK}") + "*"))
