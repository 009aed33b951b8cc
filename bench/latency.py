"""Latency of every Part-HOE variant and of the whole pipeline on this machine, with drift against fp32.

    python -m bench.latency [--quick] [--json OUT.json] [--markdown OUT.md] [--cache DIR]

What it does, in order:
1. crops: person crops of ``../shared/data/vtest.avi`` at the boxes of ``bench.bg_boxes`` (background
   subtraction) when that video exists, else of a generated clip (rendered figures, export/synthetic.py,
   pasted on a background at known boxes). Half of them calibrate the static int8 files, the other half
   measure drift and feed the timing. Never random noise.
2. models: random-init Part-HOE (``--config vits``, the official size; ``tiny`` with --quick) exported with
   export.to_onnx, then each variant file (export/quantize.py) into the cache folder.
3. HOE timing, at batch 1 and batch 3: PyTorch eager fp32 (the reference), onnxruntime (fp32 with and
   without heatmaps, offline-optimised fp32, dynamic int8, static int8 QDQ/QOperator, fp16), OpenVINO when
   installed (fp32, bf16, static int8) and CUDA when onnxruntime has it. Variants are timed interleaved
   in blocks (round after round, each variant runs one untimed call then ``per_block`` timed calls), so
   a burst of load from other processes hits every variant alike; compare variants by their ratios.
   Each entry gets median / p90 / min, the speed-up against PyTorch eager of the same graph in the same
   run, and its drift against fp32 PyTorch on the same crops (export.quantize.drift).
4. pipeline, 1 and 3 persons, on the same video: a worker subprocess that imports only runtime/ (no torch)
   runs runtime.pipeline.Pipeline frame by frame like hoe-infer (decode -> detect -> track -> crop -> hoe
   -> smooth -> write JSON lines) and reports FPS, mean ms per stage, the share of person-frames with an
   orientation, and its peak RSS (ru_maxrss from os.wait4, so the whole process). The detect stage is a
   YOLOX-nano-shaped stand-in: the nano architecture (0.91 M parameters, 0.52 GMAC at 416, random init,
   exported here) run on every frame with the real letterbox and post-processing, whose own (empty)
   detections are replaced by the bg_boxes boxes of that frame, so the tracker sees real walkers. The
   persons' boxes are the bg_boxes blobs kept as 1 or 3 stable "slots" (exactly that many boxes per frame).
   The real ``hoe-infer`` CLI also runs once (``--boxes``, so its detect stage costs ~0) for its own
   peak RSS and FPS.

JSON (``--json``): ``{"machine": {...}, "settings": {...}, "hoe": {KEY: entry}, "detector": {KEY: entry},
"pipeline": [run, ...], "targets": [check, ...]}``. A batch-1 HOE entry has the variant's name as KEY
(e.g. ``"ov_int8"``), the batch-3 entry of the same variant ``"<variant>@b3"`` (``"ov_int8@b3"``); each
entry holds ``variant``, ``batch``, ``backend``, ``model_file``, ``heatmaps``, ``median_ms``, ``p90_ms``,
``min_ms``, ``per_crop_ms``, ``runs``, ``speedup_vs_torch`` and ``drift`` (null for the PyTorch reference).
A pipeline run holds ``persons``, ``variant``, ``mode`` ("every-frame" or "round-robin"), ``detector``,
``fps``, ``stages_ms`` (decode, detect, track, crop, hoe, smooth, write), ``peak_rss_mb``,
``orientation_coverage`` and ``torch_loaded``. Every timing block records the load average and the share
of the CPUs other processes used meanwhile (``other_cpu_share``), because this machine is shared.

The models are RANDOM-INIT: the latencies are real, accuracy numbers are not, and drift on random weights
is a weak test (nearly flat softmax outputs). Nothing here asserts a time; tests/test_latency.py only checks
the structure of the --quick output.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_VIDEO = REPO.parent / "shared" / "data" / "vtest.avi"
SCHEMA = "parthoe-edge bench.latency 1"
HZ = os.sysconf("SC_CLK_TCK")
STAGES = ("decode", "detect", "track", "crop", "hoe", "smooth", "write")


# --- machine and load ---------------------------------------------------------------------------------

def cpu_count() -> int:
    return len(os.sched_getaffinity(0))


def loadavg() -> list[float]:
    try:
        return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return [float("nan")] * 3


def _busy_ticks() -> float | None:
    try:
        vals = [float(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return None
    return sum(vals) - vals[3] - (vals[4] if len(vals) > 4 else 0.0)  # all but idle and iowait


class LoadMeter:
    """How busy the CPUs were during a block, and how much of that was other processes."""

    def __enter__(self):
        self.t0, self.busy0, self.own0 = time.perf_counter(), _busy_ticks(), _own_cpu_s()
        self.load0 = loadavg()
        return self

    def __exit__(self, *exc) -> None:
        self.wall = time.perf_counter() - self.t0
        busy1, own1 = _busy_ticks(), _own_cpu_s()
        self.other_cpu_share = None
        if self.busy0 is not None and busy1 is not None and self.wall > 0:
            other_s = (busy1 - self.busy0) / HZ - (own1 - self.own0)
            self.other_cpu_share = round(max(0.0, other_s) / (self.wall * cpu_count()), 3)

    def summary(self) -> dict:
        return {"loadavg_1m_start": self.load0[0], "loadavg_1m_end": loadavg()[0],
                "other_cpu_share": self.other_cpu_share, "wall_s": round(self.wall, 1)}


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def peak_rss_mb() -> float | None:
    """This process's peak resident set (VmHWM). Unlike ru_maxrss it starts afresh at exec, so a worker
    forked from a big parent does not inherit the parent's size."""
    try:
        m = re.search(r"^VmHWM:\s*(\d+) kB", Path("/proc/self/status").read_text(), re.M)
    except OSError:
        m = None
    if m:
        return round(int(m.group(1)) / 1024.0, 1)
    import resource
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)


def machine_info() -> dict:
    info = {"cpu": platform.processor() or "", "cpus": cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "loadavg_start": loadavg()}
    try:
        text = Path("/proc/cpuinfo").read_text()
        name = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
        flags = re.search(r"^flags\s*:\s*(.+)$", text, re.M)
        info["cpu"] = name.group(1).strip() if name else info["cpu"]
        have = set(flags.group(1).split()) if flags else set()
        info["isa"] = sorted(f for f in have if f in {"avx2", "avx512f", "avx512_vnni", "avx512_bf16", "avx_vnni",
                                                      "amx_tile", "amx_int8", "amx_bf16", "avx512_fp16"})
        mem = re.search(r"^MemTotal:\s*(\d+)", Path("/proc/meminfo").read_text(), re.M)
        info["mem_gb"] = round(int(mem.group(1)) / 2**20, 1) if mem else None
    except OSError:
        pass
    import onnxruntime as ort
    info["numpy"] = np.__version__
    info["onnxruntime"] = ort.__version__
    info["onnxruntime_providers"] = ort.get_available_providers()
    try:
        import openvino
        info["openvino"] = openvino.__version__.split("-")[0]
    except ImportError:
        info["openvino"] = None
    try:
        import cv2
        info["opencv"] = cv2.__version__
    except ImportError:
        pass
    return info


# --- clip, boxes and crops ----------------------------------------------------------------------------

def bg_boxes(video: Path, out: Path, max_frames: int, prime_samples: int) -> Path:
    """bench.bg_boxes on the video (a subprocess: it is a CLI)."""
    if not out.is_file():
        cmd = [sys.executable, "-m", "bench.bg_boxes", "--video", str(video), "--output", str(out),
               "--max-frames", str(max_frames), "--prime-samples", str(prime_samples)]
        proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"bench.bg_boxes failed: {proc.stderr[-500:]}")
    return out


def read_boxes(path: Path) -> dict[int, list[list[float]]]:
    frames = {}
    for line in path.read_text().splitlines():
        if line.strip():
            rec = json.loads(line)
            frames[int(rec["frame"])] = [list(map(float, b)) for b in rec["boxes"]]
    return frames


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def person_slots(frames: dict[int, list[list[float]]], n_frames: int, persons: int) -> list[list[list[float]]]:
    """Exactly ``persons`` boxes per frame from per-frame blob boxes: each slot follows its blob by IoU,
    takes the best-scoring free blob when its own is gone, and keeps its last box when no blob is free.
    Frames before every slot was filled get the first complete frame's boxes."""
    slots: list[list[float] | None] = [None] * persons
    out: list[list[list[float]] | None] = []
    for i in range(n_frames):
        free = sorted(frames.get(i, []), key=lambda b: -(b[4] if len(b) > 4 else 1.0))
        matched = [False] * persons
        for s, prev in enumerate(slots):  # 1. each slot keeps following its own blob
            if prev is not None and free:
                j = max(range(len(free)), key=lambda k: _iou(prev, free[k]))
                if _iou(prev, free[j]) > 0.2:
                    slots[s], matched[s] = _with_score(free.pop(j)), True
        for s in range(persons):  # 2. a slot whose blob is gone takes the best free one, or keeps its box
            if not matched[s] and free:
                slots[s] = _with_score(free.pop(0))
        out.append([list(b) for b in slots] if all(b is not None for b in slots) else None)
    first = next((b for b in out if b is not None), None)
    if first is None:
        raise RuntimeError(f"the boxes never show {persons} persons at once")
    return [b if b is not None else first for b in out]


def _with_score(box) -> list[float]:
    return list(box[:4]) + [box[4] if len(box) > 4 else 1.0]


def write_boxes(path: Path, per_frame: list[list[list[float]]]) -> Path:
    with open(path, "w") as f:
        for i, boxes in enumerate(per_frame):
            f.write(json.dumps({"frame": i, "boxes": [[round(v, 2) for v in b] for b in boxes]}) + "\n")
    return path


def generated_clip(folder: Path, frames: int, seed: int = 0, hw=(576, 768), figures: int = 4):
    """A clip of rendered figures (export/synthetic.py) sliding over a background, and their boxes file."""
    import cv2

    from export.synthetic import random_background, render_sample

    video, boxes = folder / "generated.avi", folder / "generated.boxes.jsonl"
    if video.is_file() and boxes.is_file():
        return video, boxes
    rng = np.random.default_rng(seed)
    h, w = hw
    tiles = []
    for _ in range(figures):
        r = render_sample(rng, hw=(200, 110), view="full")
        x, y, bw, bh = (int(round(v)) for v in r.bbox_xywh)
        tiles.append((r.image[y:y + bh, x:x + bw].copy(), rng.uniform(40, w - 200), rng.uniform(60, h - 260),
                      rng.uniform(-4, 4)))
    background = random_background(rng, hw)
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    with open(boxes, "w") as f:
        for i in range(frames):
            img = background.copy()
            boxes_i = []
            for tile, x0, y0, vx in tiles:
                th, tw = tile.shape[:2]
                x = int(np.clip(x0 + vx * i, 0, w - tw))
                y = int(y0)
                img[y:y + th, x:x + tw] = tile
                boxes_i.append([float(x), float(y), float(x + tw), float(y + th), 1.0])
            writer.write(img)
            f.write(json.dumps({"frame": i, "boxes": boxes_i}) + "\n")
    writer.release()
    return video, boxes


def video_frame_count(video: Path) -> int:
    import cv2

    cap = cv2.VideoCapture(str(video))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    cap.release()
    return n


# --- models -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Variant:
    """One way of running the HOE model."""

    name: str
    backend: str  # "torch" | "onnxruntime" | "openvino"
    file: str  # key of the model file ("fp32", "int8_dyn", ...) or "" for torch
    heatmaps: bool = False
    device: str = "cpu"
    precision: str | None = None  # OpenVINO inference precision for the non-quantized layers
    quick: bool = False  # part of --quick
    note: str = ""


VARIANTS = [
    Variant("torch_fp32", "torch", "", quick=True, note="PyTorch eager fp32, the reference"),
    Variant("torch_fp32_kp", "torch", "", heatmaps=True, note="PyTorch eager fp32 with the heatmap branch"),
    Variant("ort_fp32", "onnxruntime", "fp32", quick=True),
    Variant("ort_fp32_kp", "onnxruntime", "fp32_kp", heatmaps=True, quick=True),
    Variant("ort_fp32_opt", "onnxruntime", "fp32_opt", note="graph optimisation saved offline (extended)"),
    Variant("ort_int8_dyn", "onnxruntime", "int8_dyn", quick=True, note="dynamic int8 MatMul/Gemm"),
    Variant("ort_int8_dyn_kp", "onnxruntime", "int8_dyn_kp", heatmaps=True),
    Variant("ort_int8_qdq_s8", "onnxruntime", "qdq_s8", quick=True, note="static QDQ s8, attention fp32"),
    Variant("ort_int8_qdq_u8", "onnxruntime", "qdq_u8", note="static QDQ u8, attention fp32"),
    Variant("ort_int8_qop_u8", "onnxruntime", "qop_u8", note="static QOperator u8, attention fp32"),
    Variant("ort_fp16", "onnxruntime", "fp16"),
    Variant("ov_fp32", "openvino", "fp32", precision="f32"),
    Variant("ov_bf16", "openvino", "fp32", precision="bf16", note="fp32 file run in bf16 (AMX)"),
    Variant("ov_int8", "openvino", "qdq_s8", precision="f32", quick=True,
            note="static QDQ s8 (attention fp32), other layers f32"),
    Variant("ov_int8_bf16", "openvino", "qdq_s8", precision="bf16", quick=True, note="static QDQ s8, other layers bf16"),
    Variant("ov_int8_attn", "openvino", "qdq_s8_attn", precision="f32", note="attention products int8 too"),
    Variant("ov_int8_nope", "openvino", "qdq_s8_nope", precision="f32", note="patch embedding fp32"),
    Variant("ov_bf16_kp", "openvino", "fp32_kp", heatmaps=True, precision="bf16"),
    Variant("ov_int8_kp", "openvino", "qdq_s8_kp", heatmaps=True, precision="f32",
            note="static QDQ s8 incl. the deconvolutions"),
    Variant("ort_cuda_fp32", "onnxruntime", "fp32", device="cuda"),
    Variant("ort_cuda_fp16", "onnxruntime", "fp16", device="cuda"),
]


def available_variants(quick: bool, names: list[str] | None) -> list[Variant]:
    import onnxruntime as ort

    from runtime.backend_openvino import openvino_available

    have_ov = openvino_available()
    have_cuda = "CUDAExecutionProvider" in ort.get_available_providers()
    out = []
    for v in VARIANTS:
        if names is not None:
            if v.name not in names and v.name != "torch_fp32":
                continue
        elif quick and not v.quick:
            continue
        if v.backend == "openvino" and not have_ov:
            continue
        if v.device == "cuda" and not have_cuda:
            continue
        out.append(v)
    return out


def build_models(cache: Path, config: str, seed: int, keys: set[str], calib: np.ndarray, log) -> tuple:
    """Export the random-init model and the variant files named by ``keys``. Returns (torch model, files)."""
    import torch

    from export.model import part_hoe
    from export.quantize import convert_fp16, optimize_offline, quantize_int8, quantize_static_int8
    from export.to_onnx import export_onnx, metadata, output_names

    torch.manual_seed(seed)
    model = part_hoe(config).eval()
    d = cache / f"{config}-seed{seed}"
    d.mkdir(parents=True, exist_ok=True)
    files = {"fp32": d / "fp32.onnx", "fp32_kp": d / "fp32_kp.onnx"}
    for key, kp in (("fp32", False), ("fp32_kp", True)):
        if not files[key].is_file():
            log(f"export {config} {'with' if kp else 'without'} heatmaps")
            export_onnx(model, files[key], kp, metadata("random-init", output_names(kp), config))
    makers = {
        "fp32_opt": lambda p: optimize_offline(files["fp32"], p),
        "int8_dyn": lambda p: quantize_int8(files["fp32"], p),
        "int8_dyn_kp": lambda p: quantize_int8(files["fp32_kp"], p),
        "qdq_s8": lambda p: quantize_static_int8(files["fp32"], p, calib),
        "qdq_u8": lambda p: quantize_static_int8(files["fp32"], p, calib, activation="u8"),
        "qop_u8": lambda p: quantize_static_int8(files["fp32"], p, calib, activation="u8", quant_format="qoperator"),
        "qdq_s8_attn": lambda p: quantize_static_int8(files["fp32"], p, calib, exclude_attention=False),
        "qdq_s8_nope": lambda p: quantize_static_int8(files["fp32"], p, calib, exclude_patch_embed=True),
        "qdq_s8_kp": lambda p: quantize_static_int8(files["fp32_kp"], p, calib,
                                                    op_types=("MatMul", "Gemm", "Conv", "ConvTranspose")),
        "fp16": lambda p: convert_fp16(files["fp32"], p),
    }
    for key in sorted(keys - {"fp32", "fp32_kp", ""}):
        path = d / f"{key}.onnx"
        if not path.is_file():
            log(f"make {key}")
            t0 = time.perf_counter()
            makers[key](path)
            log(f"  {key}: {time.perf_counter() - t0:.1f} s, {path.stat().st_size / 1e6:.1f} MB")
        files[key] = path
    return model, files


def yolox_nano_standin(path: Path, input_size: int = 416, seed: int = 0) -> Path:
    """Export a YOLOX-nano-shaped network (random init) with the official YOLOX ONNX interface.

    Same layer shapes as YOLOX-nano (depth 0.33, width 0.25, depthwise convolutions, Focus stem, SPP,
    PAFPN, decoupled head): 0.91 M parameters and 0.52 GMAC at 416x416, so it costs what the real nano
    costs. The objectness bias is set very low so it detects nothing: the benchmark's detector wrapper
    then hands the tracker the bg_boxes boxes of the frame (see ``StandInDetector``).
    """
    import torch
    from torch import nn

    if path.is_file():
        return path

    class ConvBNAct(nn.Sequential):
        def __init__(self, cin, cout, k=1, stride=1, groups=1):
            super().__init__(nn.Conv2d(cin, cout, k, stride, (k - 1) // 2, groups=groups, bias=False),
                             nn.BatchNorm2d(cout), nn.SiLU())

    class DWConv(nn.Sequential):
        def __init__(self, cin, cout, k=3, stride=1):
            super().__init__(ConvBNAct(cin, cin, k, stride, groups=cin), ConvBNAct(cin, cout, 1))

    class Bottleneck(nn.Module):
        def __init__(self, c, shortcut):
            super().__init__()
            self.a, self.b, self.shortcut = ConvBNAct(c, c, 1), DWConv(c, c, 3), shortcut

        def forward(self, x):
            y = self.b(self.a(x))
            return x + y if self.shortcut else y

    class CSP(nn.Module):
        def __init__(self, cin, cout, n, shortcut=True):
            super().__init__()
            h = cout // 2
            self.c1, self.c2, self.c3 = ConvBNAct(cin, h), ConvBNAct(cin, h), ConvBNAct(2 * h, cout)
            self.m = nn.Sequential(*[Bottleneck(h, shortcut) for _ in range(n)])

        def forward(self, x):
            return self.c3(torch.cat([self.m(self.c1(x)), self.c2(x)], 1))

    class SPP(nn.Module):
        def __init__(self, cin, cout):
            super().__init__()
            h = cin // 2
            self.c1, self.c2 = ConvBNAct(cin, h), ConvBNAct(4 * h, cout)
            self.pools = nn.ModuleList(nn.MaxPool2d(k, 1, k // 2) for k in (5, 9, 13))

        def forward(self, x):
            x = self.c1(x)
            return self.c2(torch.cat([x] + [p(x) for p in self.pools], 1))

    class Nano(nn.Module):
        def __init__(self, classes=80):
            super().__init__()
            self.stem = ConvBNAct(12, 16, 3)
            self.d2 = nn.Sequential(DWConv(16, 32, 3, 2), CSP(32, 32, 1))
            self.d3 = nn.Sequential(DWConv(32, 64, 3, 2), CSP(64, 64, 3))
            self.d4 = nn.Sequential(DWConv(64, 128, 3, 2), CSP(128, 128, 3))
            self.d5 = nn.Sequential(DWConv(128, 256, 3, 2), SPP(256, 256), CSP(256, 256, 1, False))
            self.lat, self.p4 = ConvBNAct(256, 128), CSP(256, 128, 1, False)
            self.red, self.p3 = ConvBNAct(128, 64), CSP(128, 64, 1, False)
            self.bu2, self.n3 = DWConv(64, 64, 3, 2), CSP(128, 128, 1, False)
            self.bu1, self.n4 = DWConv(128, 128, 3, 2), CSP(256, 256, 1, False)
            self.up = nn.Upsample(scale_factor=2, mode="nearest")
            self.stems = nn.ModuleList(ConvBNAct(c, 64) for c in (64, 128, 256))
            self.cls = nn.ModuleList(nn.Sequential(DWConv(64, 64), DWConv(64, 64)) for _ in range(3))
            self.reg = nn.ModuleList(nn.Sequential(DWConv(64, 64), DWConv(64, 64)) for _ in range(3))
            self.cls_pred = nn.ModuleList(nn.Conv2d(64, classes, 1) for _ in range(3))
            self.reg_pred = nn.ModuleList(nn.Conv2d(64, 4, 1) for _ in range(3))
            self.obj_pred = nn.ModuleList(nn.Conv2d(64, 1, 1) for _ in range(3))

        def forward(self, x):
            x = torch.cat([x[..., ::2, ::2], x[..., 1::2, ::2], x[..., ::2, 1::2], x[..., 1::2, 1::2]], 1)
            c3 = self.d3(self.d2(self.stem(x)))
            c4 = self.d4(c3)
            c5 = self.d5(c4)
            f5 = self.lat(c5)
            f4 = self.p4(torch.cat([self.up(f5), c4], 1))
            f4r = self.red(f4)
            p3 = self.p3(torch.cat([self.up(f4r), c3], 1))
            p4 = self.n3(torch.cat([self.bu2(p3), f4r], 1))
            p5 = self.n4(torch.cat([self.bu1(p4), f5], 1))
            outs = []
            for i, f in enumerate((p3, p4, p5)):
                f = self.stems[i](f)
                c, r = self.cls[i](f), self.reg[i](f)
                o = torch.cat([self.reg_pred[i](r), self.obj_pred[i](r).sigmoid(), self.cls_pred[i](c).sigmoid()], 1)
                outs.append(o.flatten(2))
            return torch.cat(outs, 2).permute(0, 2, 1)  # [1, N, 85], undecoded like YOLOX's export

    import warnings

    import onnx

    torch.manual_seed(seed)
    net = Nano().eval()
    with torch.no_grad():
        for conv in net.obj_pred:
            conv.bias.fill_(-30.0)  # no anchor passes the score threshold
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(net, (torch.zeros(1, 3, input_size, input_size),), str(path), input_names=["images"],
                              output_names=["output"], opset_version=17, dynamo=False)
    proto = onnx.load(str(path))
    proto.metadata_props.add(key="model_kind", value="yolox")
    proto.metadata_props.add(key="weights", value="random-init stand-in (YOLOX-nano shape)")
    onnx.save(proto, str(path))
    return path


# --- HOE timing ---------------------------------------------------------------------------------------

def make_runner(v: Variant, model, files: dict[str, Path]):
    """A callable images -> (orientation [N,72], confidence [N,1])."""
    if v.backend == "torch":
        import torch

        torch.set_num_threads(cpu_count())
        if v.heatmaps:
            def run(x):
                with torch.inference_mode():
                    _, probs, conf = model(torch.from_numpy(x))
                return probs.numpy(), conf.numpy()
        else:
            def run(x):
                with torch.inference_mode():
                    probs, conf = model.forward_orientation(torch.from_numpy(x))
                return probs.numpy(), conf.numpy()
        return run
    if v.backend == "openvino":
        from runtime.backend_openvino import OpenVinoSession

        sess = OpenVinoSession(files[v.file], precision=v.precision)
    else:
        from runtime.session import make_session, session_options

        so = None if v.device == "cuda" else session_options(shared_pool=False, intra_threads=cpu_count())
        sess = make_session(files[v.file], v.device, sess_options=so)
    names = ["orientation", "confidence"] + (["heatmaps"] if v.heatmaps else [])

    def run(x):
        out = sess.run(names, {"images": x})
        return out[0], out[1]
    return run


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
    n = len(crops) - len(crops) % batch
    probs, conf = [], []
    for i in range(0, n, batch):
        p, c = run(crops[i:i + batch])
        probs.append(np.asarray(p, np.float32))
        conf.append(np.asarray(c, np.float32).reshape(-1))
    return np.concatenate(probs), np.concatenate(conf)


def bench_hoe(variants: list[Variant], model, files, crops: np.ndarray, rounds: int, per_block: int,
              log) -> dict:
    from export.quantize import drift

    runners = {}
    for v in variants:
        try:
            runners[v.name] = make_runner(v, model, files)
        except Exception as e:  # a backend that cannot run this file is reported, not fatal
            log(f"  {v.name}: cannot run ({str(e).splitlines()[0][:160]})")
    by_name = {v.name: v for v in variants}
    results = {}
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
            times = time_interleaved(ok, x, rounds, per_block)
        load = meter.summary()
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
        for k in times:
            ref_key = "torch_fp32_kp" if by_name[k].heatmaps and "torch_fp32_kp" in times else "torch_fp32"
            key, rkey = (k, ref_key) if batch == 1 else (f"{k}@b{batch}", f"{ref_key}@b{batch}")
            results[key]["speedup_vs_torch"] = round(results[rkey]["median_ms"] / results[key]["median_ms"], 2)
            results[key]["speedup_reference"] = ref_key
    return results


def bench_detector(paths: dict[str, Path], frame: np.ndarray, rounds: int, per_block: int, log,
                   quick: bool = False) -> dict:
    """The YOLOX-nano stand-in alone (letterbox + network + post-processing) on one frame."""
    from runtime.backend_openvino import OpenVinoSession, openvino_available
    from runtime.detector import YoloxDetector
    from runtime.session import make_session, session_options

    runners = {}
    for size, path in paths.items():
        sess = make_session(path, sess_options=session_options(shared_pool=False, intra_threads=cpu_count()))
        runners[f"yolox_nano_standin@{size}/ort_fp32"] = YoloxDetector(path, session=sess)
        if openvino_available():
            if not quick:
                runners[f"yolox_nano_standin@{size}/ov_fp32"] = YoloxDetector(
                    path, session=OpenVinoSession(path, precision="f32"))
            runners[f"yolox_nano_standin@{size}/ov_bf16"] = YoloxDetector(
                path, session=OpenVinoSession(path, precision="bf16"))
    for det in runners.values():
        det(frame)
    with LoadMeter() as meter:
        times = time_interleaved(runners, frame, rounds, per_block)
    log(f"detector timing: other processes used {meter.other_cpu_share} of the CPUs")
    return {k: {"median_ms": round(float(np.median(t)), 2), "p90_ms": round(float(np.percentile(t, 90)), 2),
                "runs": len(t), "load": meter.summary()} for k, t in times.items()}


# --- pipeline -----------------------------------------------------------------------------------------

def run_pipeline_subprocess(spec: dict, cache: Path, timeout: float = 900) -> dict:
    """Run ``spec`` in a fresh worker process (runtime only), which reports its own peak RSS."""
    spec_path = cache / f"pipeline-{spec['tag']}.json"
    spec_path.write_text(json.dumps(spec))
    out_path = spec_path.with_suffix(".result.json")
    cmd = [sys.executable, "-m", "bench.latency", "--pipeline-worker", str(spec_path), "--worker-output", str(out_path)]
    return _run_measured(cmd, out_path=out_path, timeout=timeout)


def _run_measured(cmd: list[str], out_path: Path, timeout: float = 900) -> dict:
    """Run a worker command; it writes its result (with its own peak RSS) to ``out_path`` as JSON."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(REPO)})
    if proc.returncode != 0 or not out_path.is_file():
        raise RuntimeError(f"{' '.join(cmd[:4])} ... failed ({proc.returncode}): {proc.stderr[-800:]}")
    result = json.loads(out_path.read_text())
    result["process_wall_s"] = round(time.perf_counter() - t0, 1)
    return result


def cli_worker(cli_args: list[str], out_path: Path) -> int:
    """Inside a fresh process: run hoe-infer (runtime.cli.main) as a user would, then record its exit
    status, its closing summary (stderr) and this process's peak RSS."""
    import contextlib
    import io

    from runtime import cli

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(cli_args)
    text = err.getvalue()
    sys.stderr.write(text)
    out = {"exit": code, **parse_hoe_infer_summary(text), "peak_rss_mb": peak_rss_mb(),
           "torch_loaded": "torch" in sys.modules}
    out_path.write_text(json.dumps(out))
    return code


def parse_hoe_infer_summary(stderr: str) -> dict:
    """FPS and mean ms per stage from hoe-infer's closing summary."""
    out = {}
    m = re.search(r"hoe-infer: (\d+) frames.*?([\d.]+) FPS", stderr)
    if m:
        out["frames"], out["fps"] = int(m.group(1)), float(m.group(2))
    out["stages_ms"] = {s: float(ms) for s, ms in re.findall(r"(\w+) ([\d.]+) ms x\d+", stderr)}
    return out


def pipeline_worker(spec: dict) -> dict:
    """Inside the worker process: the runtime only (this function imports no torch and no export/)."""
    import runtime.pipeline as rp
    from runtime.boxes import ExternalBoxes
    from runtime.detector import YoloxDetector
    from runtime.video import JsonLinesWriter, open_source

    class StandInDetector(YoloxDetector):
        """The stand-in network's full cost, then the boxes of this frame from the boxes file."""

        def __init__(self, path, boxes: ExternalBoxes, session):
            super().__init__(path, score_thr=0.1, session=session)
            self.boxes, self.index, self.own_detections = boxes, 0, 0

        def detect(self, image_bgr):
            self.own_detections += len(self(image_bgr))
            return self.boxes.for_frame(self.index)  # the worker loop sets the frame index

    boxes = ExternalBoxes(spec["boxes"])
    det_session = None
    if spec["detector"] == "standin":
        if spec["detector_backend"] == "openvino":
            from runtime.backend_openvino import OpenVinoSession
            det_session = OpenVinoSession(spec["detector_model"], precision=spec.get("detector_precision"))
        else:
            from runtime.session import make_session
            det_session = make_session(spec["detector_model"], shared_pool=True)
        detector = StandInDetector(spec["detector_model"], boxes, det_session)
    else:
        detector = boxes
    if spec["hoe_backend"] == "openvino":
        # The bench chooses the precision and the static-shape budget per run, so it builds the estimator.
        from runtime.backend_openvino import OpenVinoHoeEstimator

        def estimator_factory(path, device="cpu", shared_pool=False, warn_untrained=True):
            est = OpenVinoHoeEstimator(path, precision=spec.get("hoe_precision"), warn_untrained=warn_untrained,
                                       compile_batches=())
            if spec["static_batches"] is not None:  # None: the backend's default budget
                est.session.max_static_batches = int(spec["static_batches"])
            # compiled ahead for every batch size the run will see
            est.session.compile_batches(range(1, min(spec["persons"], spec.get("max_crops") or 99) + 1))
            return est
        rp.HoeEstimator = estimator_factory
    config = rp.PipelineConfig(max_crops=spec.get("max_crops"), fps=10.0, detect_every=spec["detect_every"])
    pipe = rp.Pipeline(spec["model"], detector, config=config, warn_untrained=False)
    h, w = spec["frame_hw"]
    pipe.warmup((h, w), runs=3)
    ih, iw = pipe.estimator.input_hw
    for _ in range(2):
        pipe.estimator.infer(np.zeros((min(spec["persons"], spec.get("max_crops") or 99), 3, ih, iw), np.float32))
    pipe.timer.reset()
    timer = pipe.timer
    frames = persons = estimated = 0
    source = open_source(video=spec["video"], prefetch=spec.get("prefetch", False))
    writer = JsonLinesWriter(spec["output_json"])
    it = iter(source)
    t_start = time.perf_counter()
    try:
        while frames < spec["frames"]:
            t0 = time.perf_counter()
            try:
                frame = next(it)
            except StopIteration:
                break
            timer.add("decode", time.perf_counter() - t0)
            if isinstance(detector, StandInDetector):
                detector.index = frame.index
            result = pipe.process(frame)
            with timer.measure("write"):
                writer.write(result)
            frames += 1
            persons += len(result.persons)
            estimated += sum(1 for p in result.persons if p.deg is not None)
    finally:
        wall = time.perf_counter() - t_start
        writer.close()
        source.close()
    stages = {s: round(pipe.timer.mean_ms(s), 2) for s in STAGES}
    return {"frames": frames, "wall_s": round(wall, 2), "fps": round(frames / wall, 2) if wall > 0 else 0.0,
            "ms_per_frame": round(1000 * wall / max(frames, 1), 2), "stages_ms": stages,
            "persons_per_frame": round(persons / max(frames, 1), 3),
            "orientation_coverage": round(estimated / max(persons, 1), 4),
            "hoe_calls": pipe.hoe_calls, "crops": pipe.crops, "hoe_provider": pipe.estimator.provider,
            "hoe_precision": pipe.estimator.meta.precision,
            "standin_own_detections": getattr(detector, "own_detections", None),
            "torch_loaded": "torch" in sys.modules,
            "peak_rss_mb": peak_rss_mb()}


# --- report -------------------------------------------------------------------------------------------

def target_checks(res: dict) -> list[dict]:
    """The issue's targets against this run's numbers (pass/fail, for the table; never asserted)."""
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


def markdown(res: dict) -> str:
    m = res["machine"]
    lines = [f"# bench.latency ({'quick' if res['settings']['quick'] else 'full'} run)", "",
             f"Machine: {m.get('cpu')}, {m['cpus']} CPUs, ISA {', '.join(m.get('isa', []))}; onnxruntime "
             f"{m['onnxruntime']}, OpenVINO {m.get('openvino')}; load average at start {m['loadavg_start']}, "
             f"at end {m.get('loadavg_end')}.",
             f"Model: random-init `{res['settings']['config']}`; crops: {res['settings']['crops']}.", "",
             "## HOE per call", "",
             "| variant | batch | median ms | p90 ms | per crop ms | x PyTorch | max abs prob | argmax within 1 bin "
             "| cont. deg max / mean | other CPU use |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for k, e in res["hoe"].items():
        d = e["drift"]
        drift_cols = ("reference | - | -" if d is None else
                      f"{d['max_abs_prob']:.2g} | {d['argmax_within_1_bin']:.3f} | "
                      f"{d['continuous_deg_max']:.2f} / {d['continuous_deg_mean']:.2f}")
        lines.append(f"| {e['variant']}{' (heatmaps)' if e['heatmaps'] else ''} | {e['batch']} | {e['median_ms']:.1f} "
                     f"| {e['p90_ms']:.1f} | {e['per_crop_ms']:.1f} | {e['speedup_vs_torch']:.2f} | {drift_cols} "
                     f"| {e['load']['other_cpu_share']} |")
    if res.get("detector"):
        lines += ["", "## Detector stand-in (letterbox + network + post-processing)", "",
                  "| detector / backend | median ms | p90 ms |", "|---|---|---|"]
        for k, e in res["detector"].items():
            lines.append(f"| {k} | {e['median_ms']:.1f} | {e['p90_ms']:.1f} |")
    if res["pipeline"]:
        lines += ["", "## Pipeline", "",
                  "| run | persons | mode | HOE variant | detector | runner | FPS | " + " | ".join(STAGES)
                  + " | coverage | peak RSS MB | other CPU use |",
                  "|---|---|---|---|---|---|---|" + "---|" * len(STAGES) + "---|---|---|"]
        for r in res["pipeline"]:
            st = r.get("stages_ms", {})
            lines.append(f"| {r.get('tag', '')} | {r['persons']} | {r['mode']} | {r['variant']} | {r['detector']} | {r['runner']} | "
                         f"{r.get('fps', float('nan')):.1f} | "
                         + " | ".join(f"{st.get(s, 0.0):.1f}" for s in STAGES)
                         + f" | {r.get('orientation_coverage', '-')} | {r['peak_rss_mb']:.0f} | "
                           f"{r.get('load', {}).get('other_cpu_share')} |")
    if res.get("targets"):
        lines += ["", "## Targets", ""]
        if not res["targets"][0].get("applies", True):
            lines += [f"(model `{res['settings']['config']}`: the targets are for `vits`; shown for the format only)", ""]
        lines += ["| target | variant | value | pass |", "|---|---|---|---|"]
        for c in res["targets"]:
            lines.append(f"| {c['target']} | {c['variant']} | {c['value']} | {'yes' if c['pass'] else 'NO'} |")
    lines += ["", "Random-init weights: latencies are real, drift on random weights is a weak test. "
              "This machine is shared: compare variants by ratios within one run."]
    return "\n".join(lines) + "\n"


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
        print(f"pipeline {r.get('tag', ''):12s} {r['persons']} person(s) {r['mode']:11s} {r['variant']:14s} {r['detector']:22s} "
              f"{r['runner']:12s} {r.get('fps', 0):6.1f} FPS  "
              + " ".join(f"{s} {st.get(s, 0):.1f}" for s in STAGES)
              + f"  coverage {r.get('orientation_coverage', '-')}  RSS {r['peak_rss_mb']:.0f} MB")
    for c in res.get("targets", []):
        print(f"target: {c['target']}: {c['variant']} {c['value']} -> {'pass' if c['pass'] else 'FAIL'}")


# --- main ---------------------------------------------------------------------------------------------

def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m bench.latency", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="tiny model, few runs, short clip (for tests)")
    p.add_argument("--json", type=Path, help="write the results as JSON")
    p.add_argument("--markdown", type=Path, help="write the tables as Markdown")
    p.add_argument("--cache", type=Path, help="keep exported models, boxes and clips here (default: a temp folder)")
    p.add_argument("--video", default=None, help=f"video for crops and the pipeline (default {DEFAULT_VIDEO} when "
                   "it exists); 'generated' forces the generated clip")
    p.add_argument("--config", choices=("vits", "tiny"), help="model size (default vits; tiny with --quick)")
    p.add_argument("--variants", help="comma-separated HOE variants to time (torch_fp32 is always included)")
    p.add_argument("--rounds", type=int, help="timing rounds (default 6; 2 with --quick)")
    p.add_argument("--per-block", type=int, help="timed calls per variant per round (default 3; 2 with --quick)")
    p.add_argument("--frames", type=int, help="pipeline frames per run (default 300; 12 with --quick)")
    p.add_argument("--no-pipeline", action="store_true", help="skip the pipeline runs")
    p.add_argument("--pipeline-runs", help="comma-separated pipeline run tags to keep (e.g. best-1p,best-3p,rr-3p; "
                   "'hoe-infer' for the CLI run); default all")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pipeline-worker", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--worker-output", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--cli-worker", type=Path, help=argparse.SUPPRESS)
    p.add_argument("cli_args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def pipeline_specs(args, variants: list[Variant], files, det_model, video, slot_boxes, frame_hw, frames, cache):
    """The pipeline runs (each a fresh worker process).

    Full run: the onnxruntime-only pipeline (dynamic int8 HOE + onnxruntime detector) and the OpenVINO
    pipeline (static int8 HOE with bf16 elsewhere + OpenVINO bf16 detector), 1 and 3 persons; then, for
    3 persons, what each choice is worth: OpenVINO HOE next to an onnxruntime detector (two thread pools),
    all-static shapes (speed) and dynamic-only shapes (memory) against the backend's default (batch 1 static,
    one dynamic compilation for the rest), the reader thread, detection every 2nd frame, and the round-robin
    fallback (1 crop per frame). --quick: the best pipeline at 1 and 3 persons.
    """
    names = {v.name for v in variants}
    common = dict(detector="standin", detector_model=str(det_model), video=str(video), frames=frames,
                  frame_hw=list(frame_hw), mode="every-frame", detect_every=1, prefetch=False, static_batches=None)
    ort_run = dict(common, variant="ort_int8_dyn", hoe_backend="onnxruntime", hoe_precision=None,
                   model=str(files["int8_dyn"]), detector_backend="onnxruntime", detector_precision=None)
    runs = []
    if "ov_int8" in names:
        ov_variant = "ov_int8_bf16" if "ov_int8_bf16" in names or args.quick else "ov_int8"
        best = dict(common, variant=ov_variant, hoe_backend="openvino",
                    hoe_precision="bf16" if ov_variant == "ov_int8_bf16" else "f32", model=str(files["qdq_s8"]),
                    detector_backend="openvino", detector_precision="bf16")
        if args.quick:
            runs = [("best-1p", best, 1), ("best-3p", best, 3)]
        else:
            runs = [("ort-1p", ort_run, 1), ("ort-3p", ort_run, 3), ("best-1p", best, 1), ("best-3p", best, 3),
                    ("ortdet-3p", dict(best, detector_backend="onnxruntime", detector_precision=None), 3),
                    ("static-3p", dict(best, static_batches=3), 3),
                    ("dynamic-3p", dict(best, static_batches=0), 3),
                    ("prefetch-3p", dict(best, prefetch=True), 3),
                    ("detect2-3p", dict(best, detect_every=2), 3),
                    ("rr-3p", dict(best, mode="round-robin", max_crops=1), 3)]
    else:
        runs = [("ort-1p", ort_run, 1), ("ort-3p", ort_run, 3)]
        if not args.quick:
            runs.append(("rr-3p", dict(ort_run, mode="round-robin", max_crops=1), 3))
    specs = []
    for tag, spec, persons in runs:
        specs.append(dict(spec, tag=tag, persons=persons, boxes=str(slot_boxes[persons]),
                          output_json=str(cache / f"pipe-{tag}.jsonl")))
    return specs


def run(args) -> dict:
    quick = args.quick
    config = args.config or ("tiny" if quick else "vits")
    rounds = args.rounds or (2 if quick else 6)
    per_block = args.per_block or (2 if quick else 3)
    frames_wanted = args.frames or (12 if quick else 300)
    t_all = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t_all:6.1f} s] {msg}", file=sys.stderr, flush=True)

    tmp = None
    if args.cache:
        cache = args.cache
        cache.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.mkdtemp(prefix="parthoe-latency-")
        cache = Path(tmp)
    try:
        res = {"schema": SCHEMA, "machine": machine_info()}
        log(f"machine: {res['machine']['cpu']}, load {res['machine']['loadavg_start']}")
        # 1. clip and crops
        video = None if args.video == "generated" else Path(args.video) if args.video else DEFAULT_VIDEO
        if video is not None and video.is_file():
            n_video = video_frame_count(video)
            box_frames = min(n_video, max(frames_wanted, 60 if quick else 400))
            boxes = bg_boxes(video, cache / f"{video.stem}.{box_frames}.bg.jsonl", box_frames,
                             prime_samples=20 if quick else 120)
            crops_source = f"{video.name} at bench.bg_boxes boxes"
        else:
            if video is not None and args.video:
                raise SystemExit(f"error: video not found: {video}")
            box_frames = max(frames_wanted, 40)
            video, boxes = generated_clip(cache, box_frames, args.seed)
            crops_source = "generated clip of rendered figures (export/synthetic.py) at their true boxes"
        from export.quantize import calibration_crops_from_video

        n_calib, n_drift = (8, 6) if quick else (64, 24)
        n_total = 2 * max(n_calib, n_drift)  # alternate crops go to calibration and to drift/timing
        per_frame_boxes = read_boxes(boxes)
        avg = sum(len(b) for b in per_frame_boxes.values()) / max(1, len(per_frame_boxes))
        step = max(1, int(box_frames * avg / n_total))  # spread the crops over the whole clip
        crops = calibration_crops_from_video(video, boxes, n_total, every=step)
        calib, test_crops = crops[0::2][:n_calib], crops[1::2][:n_drift]
        if len(test_crops) < 3:
            test_crops = crops[:3]
        log(f"crops: {len(calib)} calibration, {len(test_crops)} drift/timing ({crops_source})")
        # 2. models
        variants = available_variants(quick, args.variants.split(",") if args.variants else None)
        model, files = build_models(cache, config, args.seed, {v.file for v in variants}
                                    | ({"int8_dyn"} | ({"qdq_s8"} if any(v.backend == "openvino" for v in variants)
                                                      else set()) if not args.no_pipeline else set()), calib, log)
        # 3. HOE timing
        res["settings"] = {"quick": quick, "config": config, "rounds": rounds, "per_block": per_block,
                           "crops": crops_source, "calibration_crops": int(len(calib)),
                           "drift_crops": int(len(test_crops)), "threads": cpu_count(),
                           "variants": [v.name for v in variants]}
        res["hoe"] = bench_hoe(variants, model, files, test_crops, rounds, per_block, log)
        # detector stand-in
        det_sizes = (416,) if quick else (416, 320)
        det_paths = {s: yolox_nano_standin(cache / f"yolox_nano_standin_{s}.onnx", s) for s in det_sizes}
        import cv2
        cap = cv2.VideoCapture(str(video))
        ok, frame = cap.read()
        cap.release()
        res["detector"] = bench_detector(det_paths, frame, rounds, per_block, log, quick)
        del model
        # 4. pipeline
        res["pipeline"] = []
        if not args.no_pipeline:
            n_frames = min(frames_wanted, box_frames)
            slot_boxes = {p: write_boxes(cache / f"slots{p}.jsonl", person_slots(per_frame_boxes, n_frames, p))
                          for p in (1, 3)}
            frame_hw = frame.shape[:2]
            specs = pipeline_specs(args, variants, files, det_paths[416], video, slot_boxes, frame_hw, n_frames,
                                   cache)
            keep = set(args.pipeline_runs.split(",")) if args.pipeline_runs else None
            specs = [sp for sp in specs if keep is None or sp["tag"] in keep]
            for spec in specs:
                log(f"pipeline {spec['tag']} ({n_frames} frames), load {loadavg()}")
                with LoadMeter() as meter:
                    r = run_pipeline_subprocess(spec, cache)
                det_prec = f" {spec['detector_precision']}" if spec["detector_precision"] else ""
                r.update(tag=spec["tag"], persons=spec["persons"], variant=spec["variant"], mode=spec["mode"],
                         detect_every=spec["detect_every"], prefetch=spec["prefetch"],
                         static_batches=spec["static_batches"] if spec["hoe_backend"] == "openvino" else None,
                         detector=f"yolox-nano stand-in@416 ({spec['detector_backend']}{det_prec}) + bg boxes",
                         runner="bench worker", load=meter.summary())
                res["pipeline"].append(r)
        if not args.no_pipeline and (keep is None or "hoe-infer" in keep):
            # the real CLI, for its own peak RSS and FPS (boxes from the file: its detect stage costs ~0)
            cli_runs = [("hoe-infer-3p", "ort_int8_dyn", "int8_dyn", "cpu")]
            if "qdq_s8" in files:
                cli_runs.append(("hoe-infer-ov-3p", "ov_int8_bf16", "qdq_s8", "openvino"))
            for tag, variant, key, device in cli_runs:
                cmd = [sys.executable, "-m", "runtime.cli", "--video", str(video), "--model", str(files[key]),
                       "--device", device, "--boxes", str(slot_boxes[3]),
                       "--output-json", str(cache / f"cli-{tag}.jsonl"), "--max-frames", str(n_frames)]
                log(f"hoe-infer (3 persons, --boxes, --device {device})")
                out_path = cache / f"cli-{tag}.result.json"
                with LoadMeter() as meter:
                    r = _run_measured([sys.executable, "-m", "bench.latency", "--cli-worker", str(out_path), "--"]
                                      + cmd[3:], out_path)
                r.update(tag=tag, persons=3, variant=variant, mode="every-frame", detect_every=1,
                         prefetch=False, detector="--boxes file (no detector)", runner="hoe-infer",
                         load=meter.summary())
                res["pipeline"].append(r)
        res["machine"]["loadavg_end"] = loadavg()
        res["targets"] = target_checks(res)
        for c in res["targets"]:  # the targets are about the official model size
            c["applies"] = config == "vits"
        res["settings"]["wall_s"] = round(time.perf_counter() - t_all, 1)
        return res
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.cli_worker:
        return cli_worker([a for a in args.cli_args if a != "--"], args.cli_worker)
    if args.pipeline_worker:
        result = pipeline_worker(json.loads(args.pipeline_worker.read_text()))
        args.worker_output.write_text(json.dumps(result))
        return 0
    res = run(args)
    print_table(res)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1))
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
