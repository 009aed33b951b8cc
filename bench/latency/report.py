"""What a run reports: the targets it checks, the console table and the Markdown tables.

The targets are the project's goals for the official model size (``vits``) on this 2-core CPU. The first
ones, in milliseconds and FPS: HOE batch 1 within 12 ms and at least 5x faster than PyTorch eager in the same
run; orientation for every person on every frame at 40 FPS with 1 person and 25 FPS with 3; peak RSS of
hoe-infer and of the pipeline worker within 500 MB without torch. Then the ratios, which carry over between
machines (issue 12; the floor: bench/latency/floor.py):

- HOE batch 1 at least 8x faster than PyTorch eager (same run);
- HOE per crop at batch 3 within 2x the bf16 floor; and an int8 variant below the bf16 floor;
- a 3-person frame (detector + every person's HOE + tracking + filtering, every frame) within 0.4x PyTorch
  eager's time for one crop;
- every walker of the clip (the ``all`` runs: orientation for every person every frame, any detector
  schedule) at 25 FPS or more, with what PyTorch eager would take for the same crops beside it.

Each check holds the value, pass/fail and, where the floor decides it, ``bound``: the best value the floor
allows (e.g. the speed-up over PyTorch of a run at the floor), and ``reachable`` (whether the goal lies
within that bound on this machine). They are shown, never asserted. Measured numbers: bench/README.md.
"""
from __future__ import annotations

from bench.latency.floor import variant_precision
from bench.latency.pipeline_runs import STAGES
from bench.latency.timing import reference_key


def target_checks(res: dict) -> list[dict]:
    """The targets (module docstring) against this run's numbers: pass/fail for the table, never asserted."""
    hoe, pipe = res["hoe"], res["pipeline"]
    checks = []
    fast = [k for k in hoe if "@" not in k and not hoe[k]["heatmaps"] and hoe[k]["device"] == "cpu"
            and hoe[k]["backend"] != "torch"]
    if fast:
        best = min(fast, key=lambda k: hoe[k]["median_ms"])
        checks.append({"target": "HOE per crop, batch 1, median <= 12 ms", "variant": best,
                       "value": hoe[best]["median_ms"], "pass": hoe[best]["median_ms"] <= 12.0})
        checks.append({"target": "HOE batch 1 >= 5x faster than PyTorch eager fp32 (same run)", "variant": best,
                       "value": hoe[best]["speedup_vs_torch"], "pass": hoe[best]["speedup_vs_torch"] >= 5.0})
    for persons, fps in ((1, 40.0), (3, 25.0)):
        runs = [r for r in pipe if r["persons"] == persons and r["mode"] == "every-frame"
                and r.get("runner") == "bench worker" and r.get("detect_every") == 1]
        if runs:
            best = max(runs, key=lambda r: r["fps"])
            checks.append({"target": f"{persons} person(s), orientation every frame, >= {fps:g} FPS",
                           "variant": best["variant"], "detector": best["detector"], "value": best["fps"],
                           "coverage": best["orientation_coverage"],
                           "pass": best["fps"] >= fps and best["orientation_coverage"] >= 0.999})
    for r in pipe:  # the frame budget on this host's fastest faithful variant, the nearest person followed
        if r.get("mode") == "budget":
            checks.append({"target": f"--target-fps {r['target_fps']:g}, {r['persons']} person(s): frames >= "
                                     f"{r['target_fps']:g} FPS (follow target's HOE share "
                                     f"{r.get('target_hoe_share', 0):.2f})",
                           "variant": r["variant"], "detector": r["detector"], "value": r["fps"],
                           "pass": r["fps"] >= r["target_fps"]})
    checks += ratio_checks(res)
    cli = [r for r in pipe if r.get("runner") == "hoe-infer"]
    for r in cli:
        checks.append({"target": "hoe-infer peak RSS <= 500 MB (no torch)", "variant": r["variant"],
                       "value": r["peak_rss_mb"], "pass": r["peak_rss_mb"] <= 500.0})
    workers = [r for r in pipe if r.get("runner") == "bench worker"]
    if workers:
        worst = max(workers, key=lambda r: r["peak_rss_mb"])
        checks.append({"target": "pipeline worker peak RSS <= 500 MB (no torch), worst run",
                       "variant": worst["variant"], "value": worst["peak_rss_mb"],
                       "pass": worst["peak_rss_mb"] <= 500.0 and not worst["torch_loaded"]})
    return checks


def ratio_checks(res: dict) -> list[dict]:
    """The issue-12 ratio targets (module docstring)."""
    hoe, pipe = res["hoe"], res["pipeline"]
    checks = []
    ref = reference_key(hoe)
    torch_ms = hoe[ref]["median_ms"]

    def fast(batch: int) -> list[str]:
        return [k for k, e in hoe.items() if e["batch"] == batch and not e["heatmaps"] and e["device"] == "cpu"
                and e["backend"] != "torch" and e.get("floor_ms")]

    b1, b3 = fast(1), fast(3)
    if b1:
        best = min(b1, key=lambda k: hoe[k]["median_ms"])
        bound = round(torch_ms / hoe[best]["floor_ms"], 2)
        machine = round(torch_ms / hoe[best]["machine_floor_ms"], 2)
        checks.append({"target": "HOE batch 1 >= 8x faster than PyTorch eager fp32 (same run)", "variant": best,
                       "value": hoe[best]["speedup_vs_torch"], "pass": hoe[best]["speedup_vs_torch"] >= 8.0,
                       "bound": bound, "reachable": bound >= 8.0, "machine_bound": machine,
                       "note": f"{hoe[best]['median_ms']} ms against PyTorch ({ref}) {torch_ms} ms; its engine's floor "
                               f"{hoe[best]['floor_ms']} ms, the CPU's {hoe[best]['machine_floor_ms']} ms "
                               f"({machine}x PyTorch)"})
    if b3:
        best = min(b3, key=lambda k: hoe[k]["per_crop_ms"])
        checks.append({"target": "HOE per crop at batch 3 <= 2x the bf16 floor", "variant": hoe[best]["variant"],
                       "value": hoe[best]["x_bf16_floor"], "pass": hoe[best]["x_bf16_floor"] <= 2.0,
                       "note": f"{hoe[best]['per_crop_ms']} ms per crop"})
        int8 = [k for k in b3 if variant_precision(hoe[k]["variant"]) == "int8"]
        if int8:
            best8 = min(int8, key=lambda k: hoe[k]["per_crop_ms"])
            e8 = hoe[best8]
            own = round(e8["floor_ms"] / 3 / e8["bf16_floor_ms_per_crop"], 2) if e8.get("bf16_floor_ms_per_crop") \
                else None
            checks.append({"target": "HOE per crop at batch 3 below the bf16 floor (int8)",
                           "variant": hoe[best8]["variant"], "value": hoe[best8]["x_bf16_floor"],
                           "pass": hoe[best8]["x_bf16_floor"] < 1.0, "bound": own,
                           "reachable": None if own is None else own < 1.0,
                           "note": f"{hoe[best8]['per_crop_ms']} ms per crop; bound = its own floor in bf16 floors"})
    workers = [r for r in pipe if r.get("runner") == "bench worker" and r["mode"] == "every-frame"
               and r.get("detect_every") == 1 and r.get("x_torch_crop")]
    three = [r for r in workers if r["persons"] == 3]
    if three:
        best = min(three, key=lambda r: r["x_torch_crop"])
        e = hoe.get(f"{best['variant']}@b3")
        bound = round(e["floor_ms"] / torch_ms, 3) if e and e.get("floor_ms") else None
        checks.append({"target": "3-person frame (detect + HOE + track + filter, every frame) <= 0.4x PyTorch "
                                 "eager's time per crop", "variant": best["variant"], "run": best.get("tag"),
                       "value": best["x_torch_crop"], "pass": best["x_torch_crop"] <= 0.4
                       and best["orientation_coverage"] >= 0.999, "bound": bound,
                       "reachable": None if bound is None else bound <= 0.4,
                       "note": f"{best['ms_per_frame']} ms a frame against PyTorch {torch_ms} ms a crop; bound = "
                               "the 3 crops' HOE floor alone, in PyTorch crop times"})
    every = [r for r in pipe if r.get("runner") == "bench worker" and r["mode"] == "every-frame"
             and r["persons"] == "all" and r.get("fps")]  # orientation every frame; any detector schedule
    if every:
        best = max(every, key=lambda r: r["fps"])
        ppf = best.get("persons_per_frame") or 0.0
        torch_fps = round(1000.0 / (ppf * torch_ms), 2) if ppf else None
        e = hoe.get(f"{best['variant']}@b3")
        bound = round(1000.0 / (ppf * e["floor_ms"] / 3), 1) if ppf and e and e.get("floor_ms") else None
        checks.append({"target": "every walker of the clip on every frame >= 25 FPS", "variant": best["variant"],
                       "run": best.get("tag"), "value": best["fps"],
                       "pass": best["fps"] >= 25.0 and best["orientation_coverage"] >= 0.999,
                       "torch_fps": torch_fps, "bound": bound, "reachable": None if bound is None else bound >= 25.0,
                       "note": f"{ppf} persons a frame (detection every {best.get('detect_every', 1)}); PyTorch "
                               f"eager for the HOE alone: {torch_fps} FPS; bound = the HOE floor alone"})
    return checks


def markdown(res: dict) -> str:
    m = res["machine"]
    lines = [f"# bench.latency ({'quick' if res['settings']['quick'] else 'full'} run)", "",
             f"Machine: {m.get('cpu')}, {m['cpus']} CPUs, ISA {', '.join(m.get('isa', []))}; onnxruntime "
             f"{m['onnxruntime']}, OpenVINO {m.get('openvino')}; load average at start {m['loadavg_start']}, "
             f"at end {m.get('loadavg_end')}.",
             f"Model: random-init `{res['settings']['config']}`; crops: {res['settings']['crops']}.", "",
             *floor_markdown(res.get("floor")),
             "## HOE per call", "",
             "| variant | batch | median ms | p90 ms | per crop ms | x PyTorch | floor ms | x floor | x CPU floor "
             "| x bf16 floor | max abs prob | argmax within 1 bin | cont. deg max / mean | other CPU use |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, e in res["hoe"].items():
        d = e["drift"]
        drift_cols = ("reference | - | -" if d is None else
                      f"{d['max_abs_prob']:.2g} | {d['argmax_within_1_bin']:.3f} | "
                      f"{d['continuous_deg_max']:.2f} / {d['continuous_deg_mean']:.2f}")
        lines.append(f"| {e['variant']}{' (heatmaps)' if e['heatmaps'] else ''} | {e['batch']} | {e['median_ms']:.1f} "
                     f"| {e['p90_ms']:.1f} | {e['per_crop_ms']:.1f} | {e['speedup_vs_torch']:.2f} | "
                     f"{_num(e.get('floor_ms'))} | {_num(e.get('x_floor'))} | {_num(e.get('x_machine_floor'))} | "
                     f"{_num(e.get('x_bf16_floor'))} | "
                     f"{drift_cols} "
                     f"| {e['load']['other_cpu_share']} |")
    if res.get("detector"):
        lines += ["", "## Detector stand-in (letterbox + network + post-processing)", "",
                  "| detector / backend | median ms | p90 ms | persons found |", "|---|---|---|---|"]
        for k, e in res["detector"].items():
            lines.append(f"| {k} | {e['median_ms']:.1f} | {e['p90_ms']:.1f} | {e.get('detections', '-')} |")
    if res["pipeline"]:
        lines += ["", "## Pipeline", "",
                  "| run | persons | mode | HOE variant | detector | runner | FPS | ms/frame | x PyTorch crop | "
                  + " | ".join(STAGES) + " | coverage | peak RSS MB | other CPU use |",
                  "|---|---|---|---|---|---|---|---|---|" + "---|" * len(STAGES) + "---|---|---|"]
        for r in res["pipeline"]:
            st = r.get("stages_ms", {})
            lines.append(f"| {r.get('tag', '')} | {r['persons']} | {r['mode']} | {r['variant']} | {r['detector']} "
                         f"| {r['runner']} | {r.get('fps', float('nan')):.1f} | {_num(r.get('ms_per_frame'))} | "
                         f"{_num(r.get('x_torch_crop'))} | "
                         + " | ".join(f"{st.get(s, 0.0):.1f}" for s in STAGES)
                         + f" | {r.get('orientation_coverage', '-')} | {r['peak_rss_mb']:.0f} | "
                           f"{r.get('load', {}).get('other_cpu_share')} |")
    if res.get("targets"):
        lines += ["", "## Targets", ""]
        if not res["targets"][0].get("applies", True):
            lines += [f"(model `{res['settings']['config']}`: the targets are for `vits`; shown for the format only)",
                      ""]
        lines += ["| target | variant | value | pass | best the floor allows | reachable | note |",
                  "|---|---|---|---|---|---|---|"]
        for c in res["targets"]:
            reach = {True: "yes", False: "no", None: "-"}[c.get("reachable")]
            lines.append(f"| {c['target']} | {c['variant']} | {c['value']} | {'yes' if c['pass'] else 'NO'} "
                         f"| {c.get('bound', '-')} | {reach} | {c.get('note', '')} |")
    lines += ["", "Random-init weights: latencies are real, drift on random weights is a weak test. "
              "This machine is shared: compare variants by ratios within one run."]
    return "\n".join(lines) + "\n"


def _num(v, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def floor_markdown(floor: dict | None) -> list[str]:
    """The floor section: the model's FLOPs and each GEMM probe's rate and the floor per crop it gives."""
    if not floor:
        return []
    m = floor["model"]
    n = floor["gemm_size"]
    lines = ["## Floor: dense matrix multiply on this CPU", "",
             f"Model `{m['config']}`: {m['gflop_per_crop']:.3f} GFLOP per crop ({m['counted']}). GEMM probe "
             f"{n} x {n} x {n} ({floor['gemm_flop'] / 1e9:.1f} GFLOP a call), timed in the HOE blocks.", "",
             "| probe | precision | GFLOP/s median | GFLOP/s best | floor ms per crop | other CPU use (b1 / b3) |",
             "|---|---|---|---|---|---|"]
    machine = ", ".join(f"{p} {m['gflops']:.0f} GFLOP/s ({m['probe']})" for p, m in floor.get("machine", {}).items())
    for k, rate in floor["gflops"].items():
        loads = " / ".join(str(b.get(k, {}).get("load", {}).get("other_cpu_share")) for b in floor["blocks"].values())
        lines.append(f"| {k} | {floor['precision'][k]} | {rate:.0f} | {floor['gflops_best'][k]:.0f} | "
                     f"{floor['floor_ms_per_crop'][k]:.2f} | {loads} |")
    return lines + ["", f"The CPU's rate per precision (best probe): {machine}.", ""]


def print_table(res: dict) -> None:
    print(f"{'variant':28s} {'batch':>5s} {'median':>8s} {'p90':>8s} {'xTorch':>7s} {'maxprob':>8s} {'arg1bin':>7s}")
    for k, e in res["hoe"].items():
        d = e["drift"] or {}
        print(f"{e['variant'] + ('+kp' if e['heatmaps'] else ''):28s} {e['batch']:5d} {e['median_ms']:8.1f} "
              f"{e['p90_ms']:8.1f} {e['speedup_vs_torch']:7.2f} {d.get('max_abs_prob', 0):8.2g} "
              f"{d.get('argmax_within_1_bin', 1):7.3f}")
    for k, e in res.get("detector", {}).items():
        print(f"{k:34s} {e['median_ms']:8.1f} {e['p90_ms']:8.1f}")
    for r in res["pipeline"]:
        st = r.get("stages_ms", {})
        print(f"pipeline {r.get('tag', ''):12s} {r['persons']} person(s) {r['mode']:11s} {r['variant']:14s} "
              f"{r['detector']:22s} {r['runner']:12s} {r.get('fps', 0):6.1f} FPS  "
              + " ".join(f"{s} {st.get(s, 0):.1f}" for s in STAGES)
              + f"  coverage {r.get('orientation_coverage', '-')}  RSS {r['peak_rss_mb']:.0f} MB")
    for k, rate in res.get("floor", {}).get("gflops", {}).items():
        print(f"floor {k:12s} {rate:8.0f} GFLOP/s -> {res['floor']['floor_ms_per_crop'][k]:.2f} ms per crop")
    for c in res.get("targets", []):
        bound = f" (floor allows {c['bound']})" if c.get("bound") is not None else ""
        print(f"target: {c['target']}: {c['variant']} {c['value']}{bound} -> {'pass' if c['pass'] else 'FAIL'}")
