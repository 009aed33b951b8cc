"""The machine's own floor: dense matrix-multiply throughput per precision and backend, and the model's FLOPs.

A HOE call cannot beat the time its multiply-accumulates take at the best rate this CPU reaches on a large
dense GEMM in the same precision and through the same library. That time is the variant's *floor*; the
variant's median time divided by it says how close to the machine the runtime is, and, unlike milliseconds,
that ratio carries over between machines of one kind (absolute times differ 2x between them).

GEMM probes (``gemm_runners``), each ``Y = A @ B`` with A [M, K] fed per call and B [K, N] a constant of the
graph, so each engine packs B once at load time, as it packs the model's weights:

- ``torch_fp32``: ``torch.matmul`` (PyTorch eager's own kernel, the reference's floor);
- ``ort_fp32``: an ONNX ``MatMul`` on onnxruntime's CPU provider;
- ``ort_int8``: an ONNX ``MatMulInteger`` (uint8 A, int8 B, int32 out) on onnxruntime: the kernel its dynamic
  int8 files call;
- ``ov_f32`` / ``ov_bf16``: the fp32 ``MatMul`` on OpenVINO with inference precision f32 / bf16;
- ``ov_int8``: the QDQ form the static int8 files use (A through QuantizeLinear/DequantizeLinear, B int8
  through DequantizeLinear per output channel, then ``MatMul``), which OpenVINO runs as an int8 GEMM.

Two floors per variant: its own engine's (``floor_ms``: each kind of MAC at the rate of the probe of its
engine and precision), and the CPU's (``machine_floor_ms``: each kind at the best rate any probe of that
precision reached; e.g. onnxruntime's int8 GEMM kernel outruns OpenVINO's on some CPUs).

FLOPs = 2 x MACs. ``model_flops`` counts the MACs of export/complexity.py (every Linear and convolution plus
the two attention products per block; norms, softmax, activations not counted) for the outputs the runtime
reads: backbone, orientation and confidence, no heatmap branch. It splits them by kind (linear layers, the
patch embedding, the confidence convolutions, the attention products), because a quantized file runs some
kinds in int8 and the rest in its float precision: its floor is the sum over kinds of FLOPs / rate of the
precision that kind runs in (``FLOOR_KINDS``).
"""
from __future__ import annotations

import numpy as np

GEMM_SIZE = 2048  # M = K = N of the probe (17.2 GFLOP a call: large enough to saturate every kernel here)
GEMM_SIZE_QUICK = 512
KINDS = ("linear", "patch_embed", "conf_conv", "attention")

# variant -> the GEMM probe whose rate bounds each kind of MAC in that variant's file and engine
FLOOR_KINDS = {
    "torch_fp32": dict.fromkeys(KINDS, "torch_fp32"),
    "ort_fp32": dict.fromkeys(KINDS, "ort_fp32"),
    "ort_fp32_opt": dict.fromkeys(KINDS, "ort_fp32"),
    "ort_fp16": dict.fromkeys(KINDS, "ort_fp32"),  # the CPU provider computes fp16 files in fp32
    # dynamic int8 quantizes MatMul/Gemm with a weight (the linear layers); convolutions and attention stay fp32
    "ort_int8_dyn": {**dict.fromkeys(KINDS, "ort_fp32"), "linear": "ort_int8"},
    **{f"ort_int8_dyn_{k}": {**dict.fromkeys(KINDS, "ort_fp32"), "linear": "ort_int8"}
       for k in ("pc", "rr", "u8", "fused")},
    "ort_int8_dyn_attn": {**dict.fromkeys(KINDS, "ort_fp32"), "linear": "ort_int8", "attention": "ort_int8"},
    # static QDQ: linear layers and convolutions int8, the attention products fp32
    "ort_int8_qdq_s8": {**dict.fromkeys(KINDS, "ort_int8"), "attention": "ort_fp32"},
    "ort_int8_qdq_u8": {**dict.fromkeys(KINDS, "ort_int8"), "attention": "ort_fp32"},
    "ort_int8_qop_u8": {**dict.fromkeys(KINDS, "ort_int8"), "attention": "ort_fp32"},
    "ov_fp32": dict.fromkeys(KINDS, "ov_f32"),
    "ov_bf16": dict.fromkeys(KINDS, "ov_bf16"),
    "ov_int8": {**dict.fromkeys(KINDS, "ov_int8"), "attention": "ov_f32"},
    "ov_int8_bf16": {**dict.fromkeys(KINDS, "ov_int8"), "attention": "ov_bf16"},
    "ov_int8_u8": {**dict.fromkeys(KINDS, "ov_int8"), "attention": "ov_f32"},
    "ov_int8_attn": dict.fromkeys(KINDS, "ov_int8"),
    "ov_int8_nope": {**dict.fromkeys(KINDS, "ov_int8"), "attention": "ov_f32", "patch_embed": "ov_f32"},
}
PRECISION_OF = {"torch_fp32": "fp32", "ort_fp32": "fp32", "ov_f32": "fp32", "ov_bf16": "bf16", "ort_int8": "int8",
                "ov_int8": "int8"}


def variant_precision(variant: str) -> str | None:
    """"int8" when the variant runs any kind of MAC in int8, else the precision of its probes (None: no
    floor mapping, e.g. CUDA)."""
    kinds = FLOOR_KINDS.get(variant)
    if kinds is None:
        return None
    precisions = {PRECISION_OF[p] for p in kinds.values()}
    return "int8" if "int8" in precisions else precisions.pop()


def model_flops(config: str) -> dict:
    """FLOPs per crop of the random-init model ``config`` without the heatmap branch, split by KINDS."""
    import torch
    from torch import nn

    from export.complexity import count_macs
    from export.model import Attention, part_hoe
    from runtime.contract import HEATMAPS, INPUT_HW

    model = part_hoe(config).eval()
    macs = count_macs(model)
    total = macs["total"] - macs[HEATMAPS]
    kinds = dict.fromkeys(KINDS, 0)
    hooks = []

    def hook_for(name):
        def hook(mod, inputs, output):
            if isinstance(mod, Attention):
                b, n, c = inputs[0].shape
                kinds["attention"] += 2 * b * n * n * c
            elif isinstance(mod, nn.Linear):
                kinds["linear"] += output.numel() * mod.in_features
            elif isinstance(mod, nn.Conv2d) and name.startswith("patch_embed"):
                kh, kw = mod.kernel_size
                kinds["patch_embed"] += output.numel() * mod.in_channels * kh * kw
            elif isinstance(mod, nn.Conv2d) and "conf" in name:
                kh, kw = mod.kernel_size
                kinds["conf_conv"] += output.numel() * (mod.in_channels // mod.groups) * kh * kw
        return hook

    for name, mod in model.named_modules():
        if isinstance(mod, (nn.Linear, nn.Conv2d, Attention)):
            hooks.append(mod.register_forward_hook(hook_for(name)))
    with torch.no_grad():
        model.forward_orientation(torch.zeros(1, 3, *INPUT_HW))
    for h in hooks:
        h.remove()
    flops = {k: 2 * int(v) for k, v in kinds.items()}
    # the kinds must add up to the complexity count (a layer missed here would lower the floor)
    if sum(flops.values()) != 2 * total:
        raise RuntimeError(f"FLOP split {flops} does not add up to 2 x {total} MACs (export/complexity.py)")
    return {"config": config, "flop_per_crop": 2 * int(total), "gflop_per_crop": round(2 * total / 1e9, 4),
            "by_kind": flops,
            "counted": "2 x MACs of Linear/Conv2d layers and the two attention products per block "
                       "(export/complexity.py), backbone + orientation + confidence, no heatmap branch"}


# --- the GEMM probes ------------------------------------------------------------------------------------------

def _matmul_model(size: int, kind: str, seed: int = 0):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(seed)
    m = k = n = size
    nodes, inits = [], []
    if kind == "fp32":
        inp = helper.make_tensor_value_info("A", TensorProto.FLOAT, [m, k])
        inits.append(numpy_helper.from_array(rng.standard_normal((k, n)).astype(np.float32), "B"))
        nodes.append(helper.make_node("MatMul", ["A", "B"], ["Y"]))
        out = helper.make_tensor_value_info("Y", TensorProto.FLOAT, [m, n])
    elif kind == "matmulinteger":
        inp = helper.make_tensor_value_info("A", TensorProto.UINT8, [m, k])
        inits += [numpy_helper.from_array(rng.integers(-127, 128, (k, n)).astype(np.int8), "B"),
                  numpy_helper.from_array(np.array(128, np.uint8), "a_zp"),
                  numpy_helper.from_array(np.array(0, np.int8), "b_zp")]
        nodes.append(helper.make_node("MatMulInteger", ["A", "B", "a_zp", "b_zp"], ["Y"]))
        out = helper.make_tensor_value_info("Y", TensorProto.INT32, [m, n])
    elif kind == "qdq":
        inp = helper.make_tensor_value_info("A", TensorProto.FLOAT, [m, k])
        inits += [numpy_helper.from_array(np.array(4.0 / 127, np.float32), "a_scale"),
                  numpy_helper.from_array(np.array(0, np.int8), "a_zp"),
                  numpy_helper.from_array(rng.integers(-127, 128, (k, n)).astype(np.int8), "Bq"),
                  numpy_helper.from_array(np.full(n, 1.0 / 127, np.float32), "b_scale"),
                  numpy_helper.from_array(np.zeros(n, np.int8), "b_zp")]
        nodes += [helper.make_node("QuantizeLinear", ["A", "a_scale", "a_zp"], ["Aq"]),
                  helper.make_node("DequantizeLinear", ["Aq", "a_scale", "a_zp"], ["Ad"]),
                  helper.make_node("DequantizeLinear", ["Bq", "b_scale", "b_zp"], ["Bd"], axis=1),
                  helper.make_node("MatMul", ["Ad", "Bd"], ["Y"])]
        out = helper.make_tensor_value_info("Y", TensorProto.FLOAT, [m, n])
    else:
        raise ValueError(kind)
    graph = helper.make_graph(nodes, f"gemm_{kind}_{size}", [inp], [out], initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    onnx.checker.check_model(model)
    return model


def gemm_files(folder, size: int) -> dict:
    """The three ONNX probe files (fp32 MatMul, MatMulInteger, QDQ MatMul) in ``folder``, made once."""
    import onnx

    out = {}
    for kind in ("fp32", "matmulinteger", "qdq"):
        path = folder / f"gemm_{kind}_{size}.onnx"
        if not path.is_file():
            onnx.save(_matmul_model(size, kind), str(path))
        out[kind] = path
    return out


def gemm_runners(folder, size: int, have_openvino: bool, log=print) -> dict:
    """{probe name: callable(ignored) -> None} for every probe this machine can run (module docstring). The
    callables ignore their argument, so they can be timed in the same interleaved rounds as the HOE runners."""
    from bench.latency.machine import cpu_count
    from runtime.engine.session import make_session, session_options

    files = gemm_files(folder, size)
    rng = np.random.default_rng(1)
    a32 = rng.standard_normal((size, size)).astype(np.float32)
    a8 = rng.integers(0, 256, (size, size)).astype(np.uint8)
    runners = {}
    import torch

    ta, tb = torch.from_numpy(a32), torch.from_numpy(rng.standard_normal((size, size)).astype(np.float32))

    def torch_run(_):
        torch.set_num_threads(cpu_count())  # a one-thread PyTorch reference runs in the same rounds
        with torch.inference_mode():
            torch.matmul(ta, tb)
    runners["torch_fp32"] = torch_run
    probes = [("ort_fp32", files["fp32"], "cpu", a32), ("ort_int8", files["matmulinteger"], "cpu", a8)]
    if have_openvino:
        probes += [("ov_f32", files["fp32"], "openvino-f32", a32), ("ov_bf16", files["fp32"], "openvino", a32),
                   ("ov_int8", files["qdq"], "openvino-f32", a32)]
    for name, path, device, a in probes:
        # onnxruntime as the variants run it: its own pool of every CPU, spinning on (turned off, its threads
        # sleep at each barrier and the probe lost a third of its rate under load: 859 against 1300 GFLOP/s)
        so = session_options(shared_pool=False, intra_threads=cpu_count()) if device == "cpu" else None
        try:
            sess = make_session(path, device, sess_options=so)
        except Exception as e:  # a backend that cannot run a probe is reported, not fatal
            log(f"  GEMM probe {name}: cannot run ({str(e).splitlines()[0][:160]})")
            continue
        runners[name] = (lambda s, x: lambda _: s.run(["Y"], {"A": x}))(sess, a)
    return runners


def gemm_entry(name: str, size: int, times_ms: list[float], load: dict) -> dict:
    """The JSON entry of one probe: its times and its rate in GFLOP/s (median and best call)."""
    flop = 2.0 * size ** 3
    med, best = float(np.median(times_ms)), float(np.min(times_ms))
    return {"probe": name, "precision": PRECISION_OF[name], "m": size, "k": size, "n": size,
            "median_ms": round(med, 3), "min_ms": round(best, 3), "runs": len(times_ms),
            "gflops": round(flop / med / 1e6, 1), "gflops_best": round(flop / best / 1e6, 1), "load": load}


def floor_ms(variant: str, batch: int, flops: dict, rates: dict, machine: bool = False) -> float | None:
    """The floor of ``variant`` for one call at ``batch``: sum over kinds of FLOPs / rate (ms); None when the
    variant has no floor mapping or a probe it needs was not measured. ``machine``: each kind at the best rate
    any probe of its precision reached (the CPU's floor, whatever the engine), not its own engine's."""
    kinds = FLOOR_KINDS.get(variant)
    if kinds is None or any(kinds[k] not in rates for k in KINDS):
        return None
    if machine:
        best = {}
        for probe, rate in rates.items():
            best[PRECISION_OF[probe]] = max(best.get(PRECISION_OF[probe], 0.0), rate)
        rates = {probe: best[PRECISION_OF[probe]] for probe in rates}
    return sum(batch * flops["by_kind"][k] / (rates[kinds[k]] * 1e9) for k in KINDS) * 1e3


def attach_floors(hoe: dict, floor: dict) -> None:
    """Add to every HOE entry its floor, its time as a multiple of it (``x_floor``), and its time per crop as a
    multiple of the bf16 floor per crop (``x_bf16_floor``); rates are the median GFLOP/s of the probes measured
    in the same block as the entry (``floor["blocks"]``)."""
    flops = floor["model"]
    for key, e in hoe.items():
        block = floor["blocks"].get(f"b{e['batch']}", {})
        rates = {k: v["gflops"] for k, v in block.items()}
        fl = floor_ms(e["variant"], e["batch"], flops, rates) if e["device"] == "cpu" else None
        bf16 = floor_ms("ov_bf16", 1, flops, rates)
        mfl = floor_ms(e["variant"], e["batch"], flops, rates, machine=True) if fl is not None else None
        e["floor_ms"] = None if fl is None else round(fl, 3)
        e["x_floor"] = None if fl is None else round(e["median_ms"] / fl, 2)
        e["machine_floor_ms"] = None if mfl is None else round(mfl, 3)
        e["x_machine_floor"] = None if mfl is None else round(e["median_ms"] / mfl, 2)
        e["floor_probes"] = FLOOR_KINDS.get(e["variant"]) if fl is not None else None
        e["bf16_floor_ms_per_crop"] = None if bf16 is None else round(bf16, 3)
        e["x_bf16_floor"] = None if bf16 is None else round(e["per_crop_ms"] / bf16, 2)


def floor_section(flops: dict, size: int, probe_times: dict) -> dict:
    """The JSON ``floor`` section: the model's FLOPs, each block's probe entries (``gemm_entry``), and over
    both blocks together each probe's median rate and the floor per crop it gives (FLOPs / rate)."""
    blocks = {b: {k: gemm_entry(k, size, t, load) for k, t in times.items()} for b, (times, load) in
              probe_times.items()}
    pooled: dict[str, list[float]] = {}
    for times, _ in probe_times.values():
        for k, t in times.items():
            pooled.setdefault(k, []).extend(t)
    summary = {k: gemm_entry(k, size, t, None) for k, t in pooled.items()}
    rates = {k: e["gflops"] for k, e in summary.items()}
    machine = {}
    for k, r in rates.items():  # the CPU's rate per precision: the best probe of that precision
        prec = PRECISION_OF[k]
        if prec not in machine or r > machine[prec]["gflops"]:
            machine[prec] = {"probe": k, "gflops": r,
                             "floor_ms_per_crop": round(flops["flop_per_crop"] / (r * 1e9) * 1e3, 3)}
    return {"model": flops, "gemm_size": size, "gemm_flop": 2 * size ** 3, "blocks": blocks, "machine": machine,
            "gflops": rates, "gflops_best": {k: e["gflops_best"] for k, e in summary.items()},
            "precision": {k: PRECISION_OF[k] for k in rates},
            "floor_ms_per_crop": {k: round(flops["flop_per_crop"] / (r * 1e9) * 1e3, 3) for k, r in rates.items()}}
