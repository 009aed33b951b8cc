"""One recording on one worker: hoe-infer's ``run`` on it, into temporary names renamed when it is complete.

``run_recording`` is what a Ray task executes (runtime/batch/schedule.py submits it); it needs no Ray itself
apart from reading the task's CPUs, so it also runs in a plain process. Its steps:

1. the model, detector and calibration files: the path the driver named when this machine has it with the
   same sha256, else the copy the driver put in Ray's object store, written once per machine into the cache
   folder (``PARTHOE_CACHE_DIR``, else ``~/.cache/parthoe-edge``) under ``batch/<sha256>/<name>``;
2. ``runtime.cli.run`` with the batch's hoe-infer options, ``--threads`` = the task's CPUs, and every output
   under ``inputs.temp_path`` (a hidden name beside the final one, with this attempt's token);
3. exit 0 (done) or 3 (the input broke mid-way; every frame before it is kept): each temporary output is
   renamed to its final name (``os.replace``, atomic on one file system; a bag folder replaces an old one);
   exit 1 or 2 (a bad input, a bad option): the temporary outputs are removed. The error line is the one
   hoe-infer prints (a ``HoeError``'s message, or the ``error:`` line of a broken stream).

While it runs, the attempt's claim file (``Job.claim``: node id, host, pid) lies beside the outputs. A worker
killed mid-way leaves its temporary outputs and its claim; the driver reads the claim (to retry on another node),
removes both (it knows the token), and tries the recording again.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from runtime.batch.inputs import TEMP_MARK, temp_path
from runtime.batch.options import file_digest, infer_args
from runtime.errors import EXIT_BROKEN, EXIT_ERROR, EXIT_OK, EXIT_USAGE, HoeError, UsageError


@dataclass(frozen=True)
class ShippedFile:
    """A file the workers read (model, detector, camera_info), as the driver saw it."""

    path: str  # the driver's absolute path
    sha256: str
    size: int
    ref: object | None = None  # a Ray ObjectRef of its bytes (None: not shipped, the path must exist)


@dataclass(frozen=True)
class Job:
    """One attempt at one recording."""

    key: str
    kind: str  # "video" or "bag"
    source: str
    outputs: dict[str, str]  # {output kind: final path}
    token: str  # names this attempt's temporary outputs
    options: dict  # options.infer_options
    files: dict[str, ShippedFile] = field(default_factory=dict)  # {hoe-infer dest: file}

    def temps(self) -> dict[str, Path]:
        """{output kind: the path hoe-infer writes}. A bag is a folder whose files rosbags names after it, so
        it is written under its final name inside a hidden temporary folder."""
        return {k: temp_path(Path(p), self.token) / Path(p).name if k == "bag" else temp_path(Path(p), self.token)
                for k, p in self.outputs.items()}

    def claim(self) -> Path:
        """The attempt's claim: a small JSON file (node id, host, pid) beside the outputs while it runs."""
        final = Path(self.outputs["json"])
        return final.with_name(f".{final.name}{TEMP_MARK}{self.token}.claim")

    def leftovers(self) -> list[Path]:
        """Everything this attempt may have left: its temporary outputs and its claim."""
        return [*(temp_path(Path(p), self.token) for p in self.outputs.values()), self.claim()]


def read_claim(job: Job) -> dict:
    """The claim of a running (or dead) attempt; {} when it has none (not started, or finished)."""
    try:
        return json.loads(job.claim().read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


@dataclass(frozen=True)
class Outcome:
    """What became of one attempt."""

    key: str
    status: int  # EXIT_OK, EXIT_BROKEN (frames kept), EXIT_ERROR (bad input) or EXIT_USAGE (bad option)
    error: str | None
    frames: int
    time_s: float
    node: str  # host name
    node_id: str  # Ray's node id ("" outside Ray)


def local_file(f: ShippedFile, fetch: Callable[[object], bytes], cache: Path) -> str:
    """A path on this machine with ``f``'s bytes: its own path when it matches, else the cached copy, written
    from ``fetch(f.ref)`` first if this machine has none. HoeError when neither is possible."""
    p = Path(f.path)
    with contextlib.suppress(OSError):
        if p.is_file() and p.stat().st_size == f.size and file_digest(p) == f.sha256:
            return str(p)
    copy = cache / "batch" / f.sha256 / p.name
    if copy.is_file() and copy.stat().st_size == f.size:
        return str(copy)
    if f.ref is None:
        raise HoeError(f"{f.path} is not on the worker {socket.gethostname()} (or differs there): put it on a path "
                       "every machine sees, or raise --ship-limit-mb above its size")
    data = fetch(f.ref)
    copy.parent.mkdir(parents=True, exist_ok=True)
    part = copy.with_name(f".{copy.name}.{os.getpid()}")
    part.write_bytes(data)
    os.replace(part, copy)  # two workers of one machine may both write it: the same bytes either way
    return str(copy)


def _commit(temp: Path, final: Path) -> None:
    if temp.is_dir() and final.is_dir():
        shutil.rmtree(final)
    os.replace(temp, final)
    if temp.parent != final.parent:  # the bag's hidden holder folder, now empty
        temp.parent.rmdir()


def remove_outputs(paths) -> None:
    """Delete temporary outputs (files or bag folders); missing ones are fine."""
    for p in paths:
        p = Path(p)
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()


def count_lines(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(block.count(b"\n") for block in iter(lambda: f.read(1 << 20), b""))


def run_recording(job: Job, threads: int | None = None, fetch: Callable[[object], bytes] | None = None) -> Outcome:
    """Run one attempt (module docstring). ``threads``: default the Ray task's CPUs (1 outside Ray);
    ``fetch``: how a shipped file's bytes are read (default ``ray.get``)."""
    from runtime.cli import MAX_IMAGE_PIXELS, run
    from runtime.engine import cache_dir

    start = time.perf_counter()
    # what hoe-infer's main sets for its process: FFmpeg quiet, no decoding of absurd image sizes
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))
    threads = threads or _task_cpus()
    temps = job.temps()
    for final in job.outputs.values():
        Path(final).parent.mkdir(parents=True, exist_ok=True)
    if "bag" in temps:
        temps["bag"].parent.mkdir()
    node_id = _node_id()
    job.claim().write_text(json.dumps({"node_id": node_id, "host": socket.gethostname(), "pid": os.getpid()}),
                           encoding="utf-8")
    status, error = EXIT_ERROR, None
    stderr = io.StringIO()
    try:
        files = {dest: local_file(f, fetch or _ray_get, cache_dir()) for dest, f in job.files.items()}
        args = infer_args(job.options, job.kind, job.source, {k: str(p) for k, p in temps.items()}, threads,
                          files)
        with contextlib.redirect_stderr(stderr):
            status = run(args)
    except UsageError as e:
        status, error = EXIT_USAGE, str(e)
    except HoeError as e:
        status, error = EXIT_ERROR, str(e)
    except BaseException:
        remove_outputs(job.leftovers())
        raise
    if error is None and status != EXIT_OK:
        lines = [ln[len("error: "):] for ln in stderr.getvalue().splitlines() if ln.startswith("error: ")]
        error = lines[-1] if lines else f"hoe-infer ended with exit code {status}"
    frames = 0
    if status in (EXIT_OK, EXIT_BROKEN):
        frames = count_lines(temps["json"]) if temps["json"].is_file() else 0
        for kind, temp in temps.items():
            if temp.exists():
                _commit(temp, Path(job.outputs[kind]))
    remove_outputs(job.leftovers())  # the claim, and anything not renamed
    return Outcome(job.key, status, error, frames, time.perf_counter() - start, socket.gethostname(), node_id)


def _task_cpus() -> int:
    try:
        import ray

        cpus = ray.get_runtime_context().get_assigned_resources().get("CPU", 1)
    except Exception:  # not inside a Ray task
        return 1
    return max(1, int(round(cpus)))


def _node_id() -> str:
    try:
        import ray

        return ray.get_runtime_context().get_node_id() if ray.is_initialized() else ""
    except Exception:  # not inside a Ray task
        return ""


def _ray_get(ref):
    import ray

    return ray.get(ref)
