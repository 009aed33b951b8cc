"""``--device auto``: the fastest faithful (model file, engine) pair on this machine, probed once and cached.

Called by ``runtime.engine.session.make_session(path, "auto")``; the full explanation, with the measured tables,
is docs/cpu_paths.md. Steps:

1. candidates: the files ``python -m export.to_onnx`` wrote next to the given one (``NAME.onnx`` and every
   ``NAME.<tag>.onnx``: ``int8``, ``qdq``, ``fp16``, ...) that are Part-HOE files of the same weights,
   configuration, outputs and crop size (read from their metadata without loading them, ``read_metadata``),
   each on every engine this machine has: onnxruntime ``cpu``, ``openvino-f32``, ``openvino`` (bf16, only on a
   CPU with native bf16: elsewhere it is the f32 run again), ``cuda`` (only with onnxruntime's CUDA provider);
2. fidelity: a candidate stays only if its numbers are faithful to the fp32 file's. The fp32 file is the
   reference on cpu, openvino-f32 and cuda; every other (file, engine) needs a ``pass`` in the file's
   ``fidelity`` metadata for that engine (written by ``export.to_onnx --check-data``; contract.py), where a
   pass on ``openvino`` (bf16 float layers) also covers ``openvino-f32`` and an fp16 file's pass on ``cpu``
   covers ``cuda`` (how to_onnx judges a GPU file). fp16 files run on ``cuda`` only. A verdict recorded with
   its CPU class (``cpu@avx2=pass``) holds on that class only (``verdicts_for``): onnxruntime's AVX2 int8
   kernel saturates where VNNI's does not (measured: the ``--int8`` ViT-S file drifts on AVX2 only);
3. probe: each candidate is opened as the run will open it and timed at batch 1 and batch 3 (one untimed call,
   then ``PROBE_RUNS`` timed ones, the fastest kept: other processes' load only ever adds time); its score is
   the mean of the two frame times, a 1-person and a 3-person frame; the ``FINALISTS`` fastest are then timed
   again in turns (``finals``), so a burst of other processes' load does not decide. Where three 1-crop calls beat one
   3-crop call by more than ``CHUNK_MARGIN``, the candidate runs crops one at a time
   (``session.ChunkedSession``) and is scored so. The times are cached per
   machine (``isa.CpuInfo.key``: CPU model, ISA flags, CPU count), thread setting, engine versions and model
   file (resolved path, size, mtime), in ``cache_dir()``; a later start with the same files on the same machine
   opens the winner without probing. ``PARTHOE_DEVICE_PROBE=0`` skips the probe and takes the order of the
   measured table ``SPEED`` for this ISA class;
4. one line on stderr says what was chosen and why (``AutoChoice.line``).

A file that is not a Part-HOE model (a person detector) has no variants: beside a HOE model (an ``AutoRun``)
it is probed on the engines the HOE choice leaves (``engines_left``: one CPU engine's thread pool per process,
as two compete for the same cores: measured, bench/README.md, "3 persons, OpenVINO HOE + onnxruntime
detector"), and ``AutoRun.line`` says both choices in one line; on its own it is probed like a model.

Portability: nothing here is x86-only. The ISA class only orders the table and says which choices are
distinct; the probe, on any CPU, is what decides.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from runtime.contract import FIDELITY, is_part_hoe, parse_fidelity
from runtime.engine.isa import CpuInfo, host_cpu
from runtime.engine.onnx_file import read_metadata

PROBE_RUNS = 3  # timed calls per batch size and candidate (after one untimed call)
PROBE_BATCHES = (1, 3)
FINALISTS = 3  # the fastest candidates of the first pass, timed again in turns (``finals``)
FINAL_ROUNDS = 3  # turns of the finalists
CHUNK_MARGIN = 1.05  # run crops one at a time only where a 3-crop call is this much slower than three 1-crop calls
CACHE_FILE = "device-auto.json"
CACHE_ENTRIES = 256  # the oldest entries go beyond this
ENGINES = {"cpu": "onnxruntime", "cuda": "onnxruntime CUDA", "openvino": "OpenVINO bf16",
           "openvino-f32": "OpenVINO f32"}
MATCH_KEYS = ("model_kind", "weights", "config", "outputs", "input_size")  # what a variant shares with its fp32 file

# Measured ms per crop at batch 1 of each (file kind, engine), random-init ViT-S (9.03 GFLOP a crop), with
# PyTorch eager's in the same run; bench/README.md, "Latency". Kinds: fp32, int8 (dynamic, ``--int8``), qdq
# (static QDQ s8, ``--int8-static``). Classes without a row are not measured; EXPECTED orders them.
SPEED = {
    "amx": {"source": "Xeon (Sapphire Rapids class, AMX), 2 cores, idle block of 2026-12-12 20:22 UTC; ov f32 "
                      "and ort qdq placed by their ratio to ort fp32 in the 20:03 run (docs/history/latency.md)",
            "eager_ms": 68.4,
            "ms": {("qdq", "openvino"): 13.9, ("fp32", "openvino"): 17.3, ("qdq", "openvino-f32"): 18.7,
                   ("int8", "cpu"): 25.8, ("fp32", "openvino-f32"): 27.8, ("qdq", "cpu"): 30.7,
                   ("fp32", "cpu"): 48.6}},
    "avx2": {"source": "AMD EPYC (Zen 3, AVX2+FMA, no AVX-512/VNNI/AMX), 2 cores, idle run of 2026-12-20 18:09 UTC "
                       "(bench/README.md, 'AVX2 host'); int8 = the 7-bit file, the faithful one on AVX2",
             "eager_ms": 129.0,
             "ms": {("int8", "cpu"): 70.8, ("fp32", "openvino-f32"): 98.3, ("fp32", "cpu"): 100.8,
                    ("qdq", "openvino-f32"): 109.9, ("qdq", "cpu"): 114.9}},
}

EXPECTED = {
    # VNNI/AVX-512: onnxruntime's and OpenVINO's int8 kernels both use vpdpbusd; OpenVINO's graph fusions won on AMX
    "vnni": (("qdq", "openvino"), ("qdq", "openvino-f32"), ("int8", "cpu"), ("fp32", "openvino"),
             ("fp32", "openvino-f32"), ("qdq", "cpu"), ("fp32", "cpu")),
    "avx512": (("int8", "cpu"), ("fp32", "openvino-f32"), ("qdq", "openvino-f32"), ("fp32", "cpu"), ("qdq", "cpu")),
    # ARM: onnxruntime's MLAS has NEON int8 kernels (sdot/udot with asimddp, smmla with i8mm); OpenVINO's ARM
    # plugin runs float through the Arm Compute Library and has few int8 paths
    "arm": (("int8", "cpu"), ("fp32", "cpu"), ("fp32", "openvino-f32"), ("qdq", "cpu"), ("qdq", "openvino-f32")),
    "generic": (("int8", "cpu"), ("fp32", "cpu"), ("fp32", "openvino-f32"), ("qdq", "cpu"), ("qdq", "openvino-f32")),
}


def table_order(isa_class: str) -> list[tuple[str, str]]:
    """(file kind, engine) pairs fastest first for an ISA class: measured where ``SPEED`` has the class."""
    if isa_class in SPEED:
        ms = SPEED[isa_class]["ms"]
        return sorted(ms, key=ms.get)
    return list(EXPECTED.get(isa_class, EXPECTED["generic"]))


def file_kind(props: dict[str, str]) -> str:
    """fp32 | fp16 | int8 (dynamic) | qdq (static QDQ) | qop (static QOperator), from a file's metadata."""
    precision = props.get("precision", "fp32")
    if precision.startswith("int8"):
        how = props.get("quantization", "")
        if how.startswith("static qoperator"):
            return "qop"
        return "qdq" if how.startswith("static") or precision == "int8-static" else "int8"
    return precision if precision in ("fp32", "fp16") else precision


# --- candidates -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Candidate:
    path: Path
    device: str
    kind: str

    @property
    def key(self) -> str:
        return f"{self.path.name} on {self.device}"


def family(path: Path) -> list[Path]:
    """The given file and the files export.to_onnx wrote beside it (``NAME.onnx``, ``NAME.<tag>.onnx``),
    given file first. NAME is the given file's stem, or its stem less the last dotted tag for a variant."""
    path = Path(path)
    props = read_metadata(path)
    stem = path.name[:-5] if path.name.endswith(".onnx") else path.stem
    base = stem.rsplit(".", 1)[0] if "." in stem and file_kind(props) != "fp32" else stem
    found = [path]
    dots = base.count(".") + 2  # NAME.<tag>.onnx: one tag, no more
    for p in sorted(path.parent.glob("*.onnx")):
        ours = p.name == f"{base}.onnx" or (p.name.startswith(f"{base}.") and p.name.count(".") == dots)
        if ours and p.resolve() != path.resolve():
            found.append(p)
    return found


def engines(cpu: CpuInfo, have_openvino: bool, have_cuda: bool) -> list[str]:
    out = ["cpu"]
    if have_openvino:
        out.append("openvino-f32")
        if cpu.bf16 and cpu.arch == "x86":  # OpenVINO's CPU plugin runs bf16 on x86-64 only (f32/f16 on ARM)
            out.append("openvino")
    if have_cuda:
        out.append("cuda")
    return out


def verdicts_for(verdicts: dict[str, str], isa_class: str | None) -> dict[str, str]:
    """{engine: verdict} that hold on this CPU class: ``engine@class`` keys of this class, and bare ``engine``
    keys (a verdict whose class was not recorded) where no key of this class says otherwise."""
    out = {k: v for k, v in verdicts.items() if "@" not in k}
    if isa_class:
        out.update({k.split("@", 1)[0]: v for k, v in verdicts.items() if k.endswith(f"@{isa_class}")})
    return out


def eligibility(kind: str, device: str, verdicts: dict[str, str]) -> str | None:
    """None when (file kind, engine) may be chosen, else why not, in a few words (module docstring, step 2).
    ``verdicts`` are those that hold on this CPU class (``verdicts_for``)."""
    if kind == "fp16":
        if device != "cuda":
            return "an fp16 file is for GPUs"
        return None if "pass" in (verdicts.get("cuda"), verdicts.get("cpu")) else "no fidelity pass"
    if kind == "fp32" and device != "openvino":
        return None
    ok = verdicts.get(device) == "pass" or (device == "openvino-f32" and verdicts.get("openvino") == "pass")
    if ok:
        return None
    return f"fidelity {verdicts[device]}" if device in verdicts else "no fidelity verdict"


def candidates(path: Path, devices: list[str], isa_class: str | None = None) -> tuple[list[Candidate], list[str]]:
    """(eligible candidates, the left-out ones in words) of a model file's family on ``devices``."""
    path = Path(path)
    ref = read_metadata(path)
    if not is_part_hoe(ref):
        return [Candidate(path, d, "fp32") for d in devices if d != "openvino"], []
    out, left = [], []
    for p in family(path):
        props = ref if p == path else read_metadata(p)
        if p != path and any(props.get(k) != ref.get(k) for k in MATCH_KEYS):
            left.append(f"{p.name} (another model's file)")
            continue
        kind, verdicts = file_kind(props), verdicts_for(parse_fidelity(props.get(FIDELITY)), isa_class)
        why = {}
        for d in devices:
            reason = eligibility(kind, d, verdicts)
            if reason is None:
                out.append(Candidate(p, d, kind))
            elif reason != "an fp16 file is for GPUs" or kind != "fp16" or "cuda" in devices:
                why.setdefault(reason, []).append(d)
        left += [f"{p.name} on {'/'.join(ds)} ({reason})" for reason, ds in why.items()]
    return out, left


# --- the probe and its cache -------------------------------------------------------------------------------
def cache_dir() -> Path:
    """``PARTHOE_CACHE_DIR``, else ``$XDG_CACHE_HOME/parthoe-edge``, else ``~/.cache/parthoe-edge``."""
    if os.environ.get("PARTHOE_CACHE_DIR"):
        return Path(os.environ["PARTHOE_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "parthoe-edge"


def engine_versions() -> str:
    import onnxruntime as ort

    try:
        from importlib.metadata import version
        ov = version("openvino")
    except Exception:
        ov = "none"
    return f"onnxruntime {ort.__version__}, openvino {ov}"


def cache_key(c: Candidate, machine: str, setting: str) -> str:
    """One probe entry's key: machine, engine versions and thread setting, and the file's path, size, mtime."""
    st = c.path.stat()
    text = f"{machine}|{setting}|{c.path.resolve()}|{st.st_size}|{st.st_mtime_ns}|{c.device}"
    return hashlib.sha256(text.encode()).hexdigest()[:24]


class ProbeCache:
    """The JSON file of probe times: {key: {"ms": {batch: ms}, "what": text, "t": unix time}}."""

    def __init__(self, folder: Path | None = None):
        self.path = (folder or cache_dir()) / CACHE_FILE
        try:
            data = json.loads(self.path.read_text())
            self.data = data if isinstance(data, dict) else {}
        except (OSError, ValueError):
            self.data = {}

    def get(self, key: str) -> dict[int, float] | None:
        entry = self.data.get(key)
        try:
            return {int(b): float(ms) for b, ms in entry["ms"].items()}
        except (TypeError, KeyError, ValueError, AttributeError):
            return None

    def put(self, key: str, ms: dict[int, float], what: str) -> None:
        self.data[key] = {"ms": {str(b): round(v, 3) for b, v in ms.items()}, "what": what, "t": time.time()}

    def save(self) -> bool:
        """Write atomically (False when the folder is not writable: the run goes on, uncached)."""
        keep = sorted(self.data.items(), key=lambda kv: kv[1].get("t", 0) if isinstance(kv[1], dict) else 0)
        self.data = dict(keep[-CACHE_ENTRIES:])
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(f".{CACHE_FILE}.{os.getpid()}")
            tmp.write_text(json.dumps(self.data, indent=0))
            os.replace(tmp, self.path)
            return True
        except OSError:
            return False


def time_session(session, batches=PROBE_BATCHES, runs: int = PROBE_RUNS) -> dict[int, float]:
    """The fastest of ``runs`` calls (after one untimed call) at each batch size, ms, on a fixed random input:
    on a shared or busy CPU other processes only add time, so the minimum is the engine's own speed."""
    inp = session.get_inputs()[0]
    dtype = np.float16 if "float16" in inp.type else np.float32
    rng = np.random.default_rng(0)
    session.prepare(batches)
    out = {}
    for b in batches:
        shape = [b if i == 0 and not isinstance(d, int) else (d if isinstance(d, int) else 1)
                 for i, d in enumerate(inp.shape)]
        if isinstance(inp.shape[0], int):
            shape[0] = inp.shape[0]
        x = {inp.name: rng.standard_normal(shape).astype(dtype)}
        session.run(None, x)
        ts = []
        for _ in range(runs):
            t0 = time.perf_counter()
            session.run(None, x)
            ts.append((time.perf_counter() - t0) * 1000.0)
        out[int(shape[0])] = min(ts)
        if isinstance(inp.shape[0], int):  # a fixed-batch model (a detector): one size is all there is
            break
    return out


def chunk_for(ms: dict[int, float]) -> int | None:
    """1 where single-crop calls beat the batched call by more than CHUNK_MARGIN (per crop), else None."""
    if 1 not in ms:
        return None
    return 1 if any(b > 1 and t > CHUNK_MARGIN * b * ms[1] for b, t in ms.items()) else None


def effective(ms: dict[int, float]) -> dict[int, float]:
    """The frame times the run will see: a batch no slower than that many single-crop calls (``chunk_for``)."""
    if chunk_for(ms) is None:
        return dict(ms)
    return {b: min(t, b * ms[1]) for b, t in ms.items()}


def _last_line(e: BaseException) -> str:
    """An engine error's last line, where OpenVINO and onnxruntime put the cause (at most 80 characters)."""
    lines = [t for t in str(e).strip().splitlines() if t.strip()]
    return lines[-1].strip()[:80] if lines else type(e).__name__


def score(ms: dict[int, float]) -> float:
    """The mean frame time over the probed batch sizes (a 1-person and a 3-person frame), as the run sees it."""
    ms = effective(ms)
    return sum(ms.values()) / len(ms)


# --- the choice ----------------------------------------------------------------------------------------
@dataclass
class AutoChoice:
    path: Path
    device: str
    line: str
    times: dict[str, dict[int, float]] = field(default_factory=dict)  # candidate key -> {batch: ms}
    session: object = None  # the probed session of the winner, when the probe just opened it
    chunk: int | None = None  # run at most this many crops a call (``session.ChunkedSession``), None: any


def finals(sessions: dict, times: dict[str, dict[int, float]], runs: int = PROBE_RUNS,
           rounds: int = FINAL_ROUNDS) -> None:
    """Time the finalists' open sessions again, one call per batch size each in turn, ``rounds`` times, keeping
    each one's fastest: the first pass probes one candidate after another, so a burst of other processes' load
    can slow one candidate and not the next (measured at load 20 on 2 cores: the probe then put a 2.5x slower
    file first). Nothing happens with fewer than two finalists."""
    if len(sessions) < 2 or runs < 1:
        return
    for _ in range(rounds):
        for k, sess in sessions.items():
            t = time_session(sess, runs=1)
            times[k] = {b: min(v, t.get(b, v)) for b, v in times[k].items()}


def choose(cands: list[Candidate], times: dict[str, dict[int, float]], isa_class: str) -> Candidate:
    """The candidate with the lowest probe ``score``; candidates without a time come after every timed one, in
    the order of the ISA class's table (``table_order``), then engine order."""
    order = {pair: i for i, pair in enumerate(table_order(isa_class))}

    def rank(c: Candidate):
        t = times.get(c.key)
        return (0, score(t), 0) if t else (1, order.get((c.kind, c.device), len(order)), 0)
    return min(cands, key=rank)


def _ms(ms: dict[int, float]) -> str:
    eff = effective(ms)
    parts = [f"{eff[b] / b:.1f} ms a crop at batch {b}" for b in sorted(eff)]
    if chunk_for(ms):
        big = max(ms)
        parts[-1] += f" (crops one at a time: one {big}-crop call took {ms[big]:.0f} ms)"
    return ", ".join(parts)


def describe(winner: Candidate, cands: list[Candidate], times: dict, left: list[str], cpu: CpuInfo,
             how: str) -> str:
    """The one line: what was chosen, its probe time, among how many, on which CPU, and what was left out."""
    t = times.get(winner.key)
    speed = _ms(t) if t else f"first in the {cpu.isa_class} table (not probed)"
    others = sorted((score(times[c.key]) / score(t), c.key) for c in cands
                    if c is not winner and times.get(c.key) and t)
    runner = f"; next {others[0][1]} x{others[0][0]:.2f}" if others else ""
    n = len(cands)
    line = (f"--device auto: {winner.path.name} on {winner.device} ({ENGINES.get(winner.device, winner.device)}), "
            f"{speed}: the fastest of {n} faithful candidate{'s' if n != 1 else ''} on {cpu.describe()} ({how})"
            f"{runner}")
    if left:
        line += f"; left out: {', '.join(left[:4])}{f' and {len(left) - 4} more' if len(left) > 4 else ''}"
    return line


def engines_left(hoe_device: str, devices: list[str]) -> list[str]:
    """The engines a detector may be probed on beside a HOE model on ``hoe_device``: one CPU engine's thread
    pool per process (two pools compete for the same cores: bench/README.md, "3 persons, OpenVINO HOE +
    onnxruntime detector"), so onnxruntime with an onnxruntime HOE, OpenVINO f32 with an OpenVINO HOE; a GPU
    HOE leaves every CPU engine free. The GPU stays a choice where there is one."""
    cpu_side = {"cpu": ["cpu"], "openvino": ["openvino-f32"], "openvino-f32": ["openvino-f32"]}
    keep = cpu_side.get(hoe_device, [d for d in devices if d != "cuda"])
    return [d for d in devices if d in keep or d == "cuda"]


@dataclass
class AutoRun:
    """One pipeline's ``--device auto``: the HOE file is chosen first, then the detector among the engines that
    choice leaves (``engines_left``); ``line`` says both in one line. Passed by the caller that opens both
    models (``runtime.pipeline.Pipeline``), so nothing is remembered between pipelines."""

    hoe: AutoChoice | None = None
    detector: AutoChoice | None = None

    def add(self, choice: AutoChoice, hoe: bool) -> None:
        if hoe:
            self.hoe = choice
        else:
            self.detector = choice

    def line(self) -> str:
        parts = [c.line.removeprefix("--device auto: ") for c in (self.hoe, self.detector) if c is not None]
        if self.hoe is not None and self.detector is not None:
            parts = [f"HOE {parts[0]}", f"detector {parts[1]}"]
        return "--device auto: " + " | ".join(parts) if parts else ""


def resolve(path: str | Path, open_session, *, threads: int | None = None, cpu: CpuInfo | None = None,
            have_openvino: bool | None = None, have_cuda: bool | None = None, cache: ProbeCache | None = None,
            probe: bool | None = None, runs: int = PROBE_RUNS, run: AutoRun | None = None) -> AutoChoice:
    """Choose for ``path`` (module docstring). ``open_session(path, device)`` opens a candidate as the run will
    (``make_session`` with the caller's settings). The probe's sessions are closed, except the winner's, which
    is returned in ``AutoChoice.session`` to be used as is (when it is also the fastest probed now). ``run``:
    the pipeline's choices so far; a detector after its HOE model is probed on the engines that one leaves."""
    path = Path(path)
    cpu = cpu or host_cpu()
    if have_openvino is None:
        from runtime.engine.openvino import openvino_available
        have_openvino = openvino_available()
    if have_cuda is None:
        import onnxruntime as ort
        have_cuda = "CUDAExecutionProvider" in ort.get_available_providers()
    devices = engines(cpu, have_openvino, have_cuda)
    hoe = is_part_hoe(read_metadata(path))
    beside = None
    if not hoe and run is not None and run.hoe is not None:
        beside = run.hoe.device
        devices = engines_left(beside, devices)
    cands, left = candidates(path, devices, cpu.isa_class)
    probe = (os.environ.get("PARTHOE_DEVICE_PROBE", "1") != "0") if probe is None else probe
    times: dict[str, dict[int, float]] = {}
    sessions: dict[str, object] = {}
    how = f"table order for {cpu.isa_class}, not probed"
    if probe and len(cands) > 1:
        cache = cache or ProbeCache()
        machine, setting = cpu.key(), f"{engine_versions()}|threads {threads or 'default'}"
        fresh, failed, keys = 0, [], {}
        for c in cands:
            key = cache_key(c, machine, setting)
            got = cache.get(key)
            if got is None:
                try:
                    sess = open_session(c.path, c.device)
                    got = time_session(sess, runs=runs)
                except Exception as e:  # an engine that cannot run this file here: not a candidate, said so
                    failed.append(f"{c.key} (failed here: {_last_line(e)})")
                    continue
                # keep the FINALISTS fastest probed sessions so far: the probe's peak is FINALISTS + 1 models
                sessions[c.key] = sess
                times[c.key] = got
                for k in sorted(sessions, key=lambda k: score(times[k]))[FINALISTS:]:
                    del sessions[k]
                del sess
                keys[c.key] = key
                fresh += 1
            times[c.key] = got
        finals(sessions, times, runs)  # the fastest again, in turns: a burst of foreign load hits each alike
        for k, key in keys.items():
            cache.put(key, times[k], f"{k} on {cpu.describe()}")
        cands = [c for c in cands if c.key in times]
        left += failed
        saved = cache.save() if fresh else True
        how = ("probed now" if fresh == len(cands) else "cached probe" if not fresh else f"{fresh} probed now") + \
            ("" if saved else f", cache {cache.path.parent} not writable")
    elif len(cands) == 1:
        how = "the only one"
    if not cands:  # e.g. an int8 file given alone, without a verdict: the user's file, on the reference engine
        return AutoChoice(path, "cpu", f"--device auto: {path.name} on cpu (onnxruntime): no faithful candidate "
                                       f"({', '.join(left) or 'none found'}); running the given file as is")
    winner = choose(cands, times, cpu.isa_class)
    line = describe(winner, cands, times, left, cpu, how)
    if beside is not None:
        line += f"; on the engines the HOE model's {beside} leaves ({', '.join(d for d in devices if d != 'openvino')})"
    choice = AutoChoice(winner.path, winner.device, line, times, sessions.pop(winner.key, None),
                        chunk_for(times.get(winner.key, {})))
    sessions.clear()
    if run is not None:
        run.add(choice, hoe)
    return choice


__all__ = ["AutoChoice", "AutoRun", "Candidate", "ProbeCache", "SPEED", "cache_dir", "candidates", "choose",
           "describe", "eligibility", "engines_left", "family", "file_kind", "read_metadata", "resolve", "table_order"]
