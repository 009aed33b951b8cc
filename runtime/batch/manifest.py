"""The manifest: ``OUTPUT_DIR/manifest.json``, what a batch has done, per recording.

Only the driver (the hoe-batch process) writes it, after every change of state, to a temporary file that is
then renamed over the old one, so a reader (or a driver killed at any point) sees either the old or the new
file, never half of one. Per recording (keyed by ``Recording.key``):

==============  ==========================================================================================
state           ``done`` (outputs complete under their final names), ``failed`` (``error`` says why),
                ``running`` (handed to Ray: seen while a batch runs, or after one was killed outright),
                ``pending`` (to do: not started, or cancelled by Ctrl-C / SIGTERM)
options_sha256  ``options.options_digest``: the hoe-infer options and the outputs asked for
model_sha256    sha256 of the model file's bytes
frames          frames written (the JSON lines' lines); for a failed recording, those before it broke
time_s          the last attempt's seconds on its worker, loading the model included
error           the one line hoe-infer gives for this input (without ``error:``), or why the worker died
attempts        how many times it was started
node            the host name of the worker that ran it last
input_size,     the recording as it was when it was done: a recording that changed since is done again
input_mtime_ns
outputs         {kind: path relative to the output folder}
==============  ==========================================================================================

A recording is skipped by the next batch when it is ``done`` with the same options and model hashes, the same
size and time stamp, and every output still there (``Manifest.is_done``); everything else is done again.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from runtime.batch.inputs import Recording
from runtime.errors import HoeError

MANIFEST_NAME = "manifest.json"
FORMAT = 1  # the manifest's own format version


@dataclass
class Entry:
    """One recording's line of the manifest (the table in the module docstring)."""

    source: str
    state: str = "pending"
    options_sha256: str = ""
    model_sha256: str = ""
    frames: int = 0
    time_s: float = 0.0
    error: str | None = None
    attempts: int = 0
    node: str | None = None
    input_size: int = 0
    input_mtime_ns: int = 0
    outputs: dict[str, str] = field(default_factory=dict)
    finished_at: str | None = None


class Manifest:
    """The manifest file of one output folder."""

    def __init__(self, out_dir: str | Path):
        self.path = Path(out_dir) / MANIFEST_NAME
        self.entries: dict[str, Entry] = {}
        self.settings: dict = {}
        if self.path.is_file():
            try:
                data = json.loads(self.path.read_text(encoding="utf-8"))
                known = set(Entry.__dataclass_fields__)
                self.entries = {k: Entry(**{f: v for f, v in e.items() if f in known})
                                for k, e in data.get("recordings", {}).items()}
                self.settings = data.get("settings", {})
            except (ValueError, TypeError, AttributeError) as e:
                raise HoeError(f"{self.path} is not a hoe-batch manifest ({e}): move it away, or choose another "
                               "--output-dir") from None

    def is_done(self, rec: Recording, options_sha: str, model_sha: str, out_dir: Path) -> bool:
        e = self.entries.get(rec.key)
        return (e is not None and e.state == "done" and e.options_sha256 == options_sha
                and e.model_sha256 == model_sha and e.input_size == rec.size and e.input_mtime_ns == rec.mtime_ns
                and bool(e.outputs) and all((out_dir / p).exists() for p in e.outputs.values()))

    def entry(self, rec: Recording) -> Entry:
        e = self.entries.get(rec.key)
        if e is None or e.source != rec.source:
            e = self.entries[rec.key] = Entry(source=rec.source)
        return e

    def finish(self, e: Entry, state: str) -> None:
        e.state = state
        e.finished_at = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())

    def save(self) -> None:
        """Write the whole file atomically (temporary file, fsync, rename)."""
        data = {"format": FORMAT, "tool": "hoe-batch", "settings": self.settings,
                "recordings": {k: asdict(e) for k, e in sorted(self.entries.items())}}
        tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
