"""Interleaved timing of the HOE variants and of the detector stand-in, with drift against PyTorch fp32.

Interleaved blocks: round after round, each runner makes one untimed call and then ``per_block`` timed calls.
A burst of load from other processes then lands on every runner alike, so the ratios between runners stay
fair on a shared machine even when the absolute times do not. Per runner: median, p90 and min of its timed
calls, in milliseconds.
"""
from __future__ import annotations

import time

import numpy as np

from bench.latency.machine import LoadMeter, cpu_count, loadavg
from bench.latency.variants import REFERENCES, Variant, make_runner


def reference_key(hoe: dict, batch: int = 1) -> str:
    """The HOE entry that is "PyTorch eager" at ``batch``: the faster (median) of PyTorch on every CPU and on
    one thread (variants.py REFERENCES: under load the multi-thread run can be many times slower)."""
    keys = [k if batch == 1 else f"{k}@b{batch}" for k in REFERENCES]
    return min((k for k in keys if k in hoe), key=lambda k: hoe[k]["median_ms"])


def time_interleaved(runners: dict, x: np.ndarray, rounds: int, per_block: int) -> dict[str, list[float]]:
    """Round after round, each runner: one untimed call, then ``per_block`` timed calls (ms)."""
    times = {k: [] for k in runners}
    for _ in range(rounds):
        for k, run in runners.items():
            run(x)
            for _ in range(per_block):
                t0 = time.perf_counter()
                run(x)
                times[k].append(1000.0 * (time.perf_counter() - t0))
    return times


def outputs_for(run, crops: np.ndarray, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """(probabilities, confidences) of every crop, in batches of ``batch`` (a last partial batch is left out)."""
    n = len(crops) - len(crops) % batch
    probs, conf = [], []
    for i in range(0, n, batch):
        p, c = run(crops[i:i + batch])
        probs.append(np.asarray(p, np.float32))
        conf.append(np.asarray(c, np.float32).reshape(-1))
    return np.concatenate(probs), np.concatenate(conf)


def bench_hoe(variants: list[Variant], model, files, crops: np.ndarray, rounds: int, per_block: int,
              log, probes: dict | None = None) -> tuple[dict, dict]:
    """The JSON ``hoe`` section: one entry per variant at batch 1 (key: its name) and at batch 3
    (``name@b3``). A variant the backend cannot open or run is reported in the log and left out.

    ``probes`` (bench/latency/floor.py ``gemm_runners``) are timed in the same interleaved rounds as the
    variants, so the floor of each block is measured under that block's load. Returns (the ``hoe`` section,
    {"b1" | "b3": ({probe: times in ms}, the block's load)})."""
    from export.quantize import drift

    runners = {}
    for v in variants:
        try:
            runners[v.name] = make_runner(v, model, files)
        except Exception as e:  # a backend that cannot run this file is reported, not fatal
            log(f"  {v.name}: cannot run ({str(e).splitlines()[0][:160]})")
    by_name = {v.name: v for v in variants}
    probes = probes or {}
    results, probe_times = {}, {}
    for batch in (1, 3):
        x = np.ascontiguousarray(crops[:batch])
        ref_p, ref_c = outputs_for(runners["torch_fp32"], crops, batch)
        ok = {}
        for k, run in runners.items():  # warm-up (OpenVINO compiles this batch size here)
            try:
                for _ in range(2):
                    run(x)
                ok[k] = run
            except Exception as e:
                log(f"  {k} @b{batch}: failed ({str(e).splitlines()[0][:160]})")
        log(f"timing {len(ok)} variants at batch {batch} ({rounds} rounds x {per_block}), load {loadavg()}")
        with LoadMeter() as meter:
            times = time_interleaved({**ok, **{f"gemm:{k}": run for k, run in probes.items()}}, x, rounds, per_block)
        load = meter.summary()
        probe_times[f"b{batch}"] = ({k: times.pop(f"gemm:{k}") for k in probes}, load)
        log(f"  other processes used {load['other_cpu_share']} of the CPUs meanwhile")
        for k, t in times.items():
            v = by_name[k]
            d = None
            if k != "torch_fp32":
                p, c = outputs_for(ok[k], crops, batch)
                d = {m: round(val, 6) for m, val in drift(ref_p, p, ref_c, c).items()}
            key = k if batch == 1 else f"{k}@b{batch}"
            results[key] = {
                "variant": k, "batch": batch, "backend": v.backend, "device": v.device, "model_file": v.file or None,
                "precision": v.precision, "heatmaps": v.heatmaps, "note": v.note,
                "median_ms": round(float(np.median(t)), 2), "p90_ms": round(float(np.percentile(t, 90)), 2),
                "min_ms": round(float(np.min(t)), 2), "per_crop_ms": round(float(np.median(t)) / batch, 2),
                "runs": len(t), "drift": d, "drift_crops": int(len(ref_p)), "load": load}
        ref = reference_key(results, batch).split("@")[0]
        for k in times:  # against PyTorch eager of the same graph (with heatmaps: the heatmap reference)
            ref_key = "torch_fp32_kp" if by_name[k].heatmaps and "torch_fp32_kp" in times else ref
            key, rkey = (k, ref_key) if batch == 1 else (f"{k}@b{batch}", f"{ref_key}@b{batch}")
            results[key]["speedup_vs_torch"] = round(results[rkey]["median_ms"] / results[key]["median_ms"], 2)
            results[key]["speedup_reference"] = ref_key
    return results, probe_times


def kind_runners(folder) -> dict:
    """One runner per detector kind the runtime reads (bench/detector_standins.py ``standin_paths``: YOLOX,
    ultralytics raw and ``nms=True``, RTMDet end2end), each its own class from ``load_detector`` on its own
    onnxruntime pool of every CPU. Their networks are constants, so they time pre- and post-processing only."""
    from bench.detector_standins import standin_paths
    from runtime.detect.load import load_detector
    from runtime.engine.session import make_session, session_options

    runners = {}
    for kind, p in standin_paths(folder).items():
        cls = type(load_detector(p))
        runners[f"{kind}/pre+post only (constant network)"] = cls(
            p, score_thr=0.1, session=make_session(p, sess_options=session_options(shared_pool=False,
                                                                                    intra_threads=cpu_count())))
    return runners


def bench_detector(paths: dict[int, object], frame: np.ndarray, rounds: int, per_block: int, log,
                   quick: bool = False, kinds_folder=None) -> dict:
    """The YOLOX-nano stand-in alone (letterbox + network + post-processing) on one frame, per input size:
    onnxruntime fp32, and with openvino installed OpenVINO bf16 (and f32 unless --quick); and, with
    ``kinds_folder``, every detector kind's pre- and post-processing (``kind_runners``), in the same rounds.
    Entries: ``median_ms``, ``p90_ms``, ``runs``, ``load``, ``detections`` (persons found on the frame)."""
    from runtime.detect.yolox import YoloxDetector
    from runtime.engine.openvino import openvino_available
    from runtime.engine.session import make_session, session_options

    devices = {"ort_fp32": "cpu"}
    if openvino_available():
        devices.update({} if quick else {"ov_fp32": "openvino-f32"})
        devices["ov_bf16"] = "openvino"
    runners = {}
    for size, path in paths.items():
        for tag, device in devices.items():
            so = session_options(shared_pool=False, intra_threads=cpu_count()) if device == "cpu" else None
            runners[f"yolox_nano_standin@{size}/{tag}"] = YoloxDetector(
                path, session=make_session(path, device, sess_options=so))
    if kinds_folder is not None:
        runners.update(kind_runners(kinds_folder))
    found = {k: len(det(frame)) for k, det in runners.items()}
    with LoadMeter() as meter:
        times = time_interleaved(runners, frame, rounds, per_block)
    log(f"detector timing: other processes used {meter.other_cpu_share} of the CPUs")
    return {k: {"median_ms": round(float(np.median(t)), 2), "p90_ms": round(float(np.percentile(t, 90)), 2),
                "runs": len(t), "detections": found[k], "load": meter.summary()} for k, t in times.items()}
