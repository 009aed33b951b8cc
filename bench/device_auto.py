"""Does ``--device auto`` run the fastest faithful file? Every faithful (file, engine) pair of a family timed in
turns, against what auto chose.

    python -m bench.device_auto --model parthoe_s.onnx [--rounds 4] [--threads N]

The family is what ``export.to_onnx`` wrote beside ``--model`` with its fidelity verdicts (``--check-video`` or
``--check-data``); the faithful pairs are those ``runtime.engine.auto.candidates`` keeps on this CPU class. The
reference: every pair opened at once, ``--rounds`` rounds in turns, each pair one untimed and 3 timed calls at
batch 1 and batch 3 per round, the fastest call kept (foreign load only adds time), scored as auto scores (the
mean of a 1-person and a 3-person frame). Then auto chooses with a fresh probe cache, as a first start does. The
report: the table fastest first, auto's choice and its score against the fastest, the CPU and the load.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from runtime.errors import CommandParser, HoeError, guarded_main

CALLS = 3  # timed calls per batch size per round


def reference_times(cands, threads: int | None, rounds: int) -> dict[str, dict[int, float]]:
    from runtime.engine.session import make_session

    sessions = {c.key: make_session(c.path, c.device, shared_pool=True, threads=threads) for c in cands}
    rng = np.random.default_rng(0)
    x = {b: rng.standard_normal((b, 3, 256, 192)).astype(np.float32) for b in (1, 3)}
    best = {k: {1: float("inf"), 3: float("inf")} for k in sessions}
    for _ in range(rounds):
        for k, s in sessions.items():
            for b in (1, 3):
                s.run(None, {"images": x[b]})
                for _ in range(CALLS):
                    t0 = time.perf_counter()
                    s.run(None, {"images": x[b]})
                    best[k][b] = min(best[k][b], (time.perf_counter() - t0) * 1e3)
    return best


def run(argv=None) -> int:
    p = CommandParser(prog="python -m bench.device_auto", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, required=True, help="the fp32 file of an exported family")
    p.add_argument("--rounds", type=int, default=4, help="reference rounds (default 4)")
    p.add_argument("--threads", type=int, default=None, help="engine threads (default: one per core)")
    args = p.parse_args(argv)
    if not args.model.is_file():
        raise HoeError(f"model not found: {args.model}; give the fp32 file an export wrote")
    if args.rounds < 1:
        raise HoeError(f"--rounds must be at least 1, got {args.rounds}")
    from runtime.engine import auto
    from runtime.engine.isa import host_cpu
    from runtime.engine.openvino import openvino_available
    from runtime.engine.session import make_session

    cpu = host_cpu()
    with open("/proc/loadavg") as f:
        load = " ".join(f.read().split()[:3])
    devices = auto.engines(cpu, openvino_available(), False)
    cands, left = auto.candidates(args.model, devices, cpu.isa_class)
    if not cands:
        raise HoeError(f"no faithful candidate beside {args.model}: {', '.join(left) or 'no Part-HOE family'}")
    ref = reference_times(cands, args.threads, args.rounds)
    with tempfile.TemporaryDirectory() as cache:
        choice = auto.resolve(args.model, lambda q, d: make_session(q, d, shared_pool=True, threads=args.threads),
                              threads=args.threads, cpu=cpu, cache=auto.ProbeCache(Path(cache)))
    print(f"{cpu.describe()}, load {load} at the start; reference: {args.rounds} rounds in turns, fastest of "
          f"{args.rounds * CALLS} calls per batch size")
    ranked = sorted(ref, key=lambda k: auto.score(ref[k]))
    for k in ranked:
        print(f"  {k:40s} batch 1 {ref[k][1]:7.1f} ms, batch 3 {ref[k][3] / 3:7.1f} ms a crop, "
              f"score {auto.score(ref[k]):7.1f}")
    chosen = f"{choice.path.name} on {choice.device}"
    ratio = auto.score(ref[chosen]) / auto.score(ref[ranked[0]])
    print(f"auto chose {chosen}: x{ratio:.2f} the fastest faithful ({ranked[0]}); left out: {', '.join(left)}")
    return 0


def main(argv=None) -> int:
    return guarded_main(run, argv)


if __name__ == "__main__":
    sys.exit(main())
