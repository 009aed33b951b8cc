"""Stand-in ONNX files for every detector kind ``runtime.detect.load.load_detector`` knows, built with onnx.helper.

Each stand-in has the real interface of its kind (input and output names, shapes, dtypes, and the metadata its
exporter writes) and a *constant* answer chosen by the caller: the graph reads its input (onnxruntime checks
the input shape on every call) but returns the same raw output for every frame. The tests use them to check
the decoding against hand-computed boxes; ``bench`` uses them to time each kind's pre- and post-processing
(the network itself costs nothing here). Interfaces (docs/detectors.md):

- YOLOX (official release): ``images`` [1, 3, S, S] -> ``output`` [1, N, 5 + C], raw (undecoded);
- ultralytics YOLO detect (``yolo export format=onnx``): ``images`` [1, 3, H, W] -> ``output0`` [1, 4 + nc, N]
  (cx, cy, w, h in input pixels, then class scores), or with ``nms=True`` [1, max_det, 6]; metadata_props
  ``author``, ``task``, ``names`` (a dict repr), ``imgsz``, ``stride``, ``batch``, ``args``, ...;
- MMDeploy end2end (RTMDet as rtmlib ships it): ``input`` [1, 3, H, W] -> ``dets`` [1, N, 5] float32 and
  ``labels`` [1, N] int64, no metadata.

``standin_paths(folder)`` writes one file of each kind with a handful of persons (and non-persons) in a
768 x 576 frame and returns their paths; ``time_pre_post`` times letterbox, network call and decoding of each.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

COCO_NAMES = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat", "traffic light",
    "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog", "horse", "sheep", "cow",
    "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella", "handbag", "tie", "suitcase", "frisbee",
    "skis", "snowboard", "sports ball", "kite", "baseball bat", "baseball glove", "skateboard", "surfboard",
    "tennis racket", "bottle", "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple",
    "sandwich", "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch",
    "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard", "cell phone",
    "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase", "scissors", "teddy bear",
    "hair drier", "toothbrush",
)
_ONNX_TYPE = {np.dtype(np.float32): TensorProto.FLOAT, np.dtype(np.float16): TensorProto.FLOAT16,
              np.dtype(np.int64): TensorProto.INT64}


def constant_model(path, input_name: str, input_shape: list, outputs: dict[str, np.ndarray],
                   metadata: dict[str, str] | None = None, output_shapes: dict[str, list] | None = None,
                   input_dtype=np.float32, opset: int = 17) -> Path:
    """An ONNX file with one image input and constant outputs (float outputs read the input: + 0 * mean).

    ``output_shapes`` overrides the declared shape of an output (e.g. a string for a dynamic dimension)."""
    itype = _ONNX_TYPE[np.dtype(input_dtype)]
    nodes = [helper.make_node("Cast", [input_name], ["x32"], to=TensorProto.FLOAT),
             helper.make_node("ReduceMean", ["x32"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"])]
    inits = [numpy_helper.from_array(np.zeros((), np.float32), "zero")]
    outs = []
    for name, value in outputs.items():
        value = np.asarray(value)
        inits.append(numpy_helper.from_array(value, f"{name}_const"))
        if value.dtype == np.float32:
            nodes.append(helper.make_node("Add", ["z", f"{name}_const"], [name]))
        else:
            nodes.append(helper.make_node("Identity", [f"{name}_const"], [name]))
        shape = (output_shapes or {}).get(name, list(value.shape))
        outs.append(helper.make_tensor_value_info(name, _ONNX_TYPE[value.dtype], shape))
    graph = helper.make_graph(nodes, "detector_standin", [helper.make_tensor_value_info(input_name, itype,
                                                                                         list(input_shape))],
                              outs, initializer=inits)
    return save_graph(graph, path, opset, metadata, producer="parthoe-edge detector stand-in")


def save_graph(graph, path, opset: int, metadata: dict[str, str] | None = None, producer: str = "parthoe-edge",
               ir_version: int = 8) -> Path:
    """Wrap an onnx.helper graph in a model with ``metadata``, check it with onnx's checker and save it."""
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], ir_version=ir_version,
                              producer_name=producer)
    for k, v in (metadata or {}).items():
        model.metadata_props.add(key=k, value=v)
    onnx.checker.check_model(model)
    path = Path(path)
    onnx.save(model, str(path))
    return path


def ultralytics_metadata(names=COCO_NAMES, imgsz=(640, 640), task: str = "detect", nms: bool = False,
                         batch: int = 1, dynamic: bool = False, stride: int = 32) -> dict[str, str]:
    """The metadata_props ultralytics' exporter writes (each value the str() of a Python value)."""
    names = dict(enumerate(names)) if not isinstance(names, dict) else names
    meta = {
        "description": "Ultralytics YOLO11n model trained on coco.yaml", "author": "Ultralytics",
        "date": "2025-01-01T00:00:00", "version": "8.3.0", "license": "AGPL-3.0 License (https://ultralytics.com/license)",
        "docs": "https://docs.ultralytics.com", "stride": stride, "task": task, "batch": batch,
        "imgsz": list(imgsz), "names": names,
        "args": {"batch": batch, "dynamic": dynamic, "half": False, "simplify": True, "opset": None, "nms": nms},
        "channels": 3,
    }
    if task == "pose":
        meta["kpt_shape"] = [17, 3]
    return {k: str(v) for k, v in meta.items()}


def ultralytics_standin(path, output: np.ndarray, imgsz=(640, 640), names=COCO_NAMES, task: str = "detect",
                        nms: bool = False, dynamic: bool = False, metadata: dict[str, str] | None = None) -> Path:
    """An ultralytics export: ``images`` [1, 3, H, W] -> ``output0`` = ``output`` ([1, 4+nc, N] raw, or
    [1, max_det, 6] with ``nms``); ``metadata`` replaces the exporter's map when given."""
    h, w = imgsz
    ishape = ["batch", 3, "height", "width"] if dynamic else [1, 3, h, w]
    out = np.asarray(output, np.float32)
    oshape = {"output0": ["batch", out.shape[1], "anchors"] if dynamic and not nms else
              ["batch", out.shape[1], out.shape[2]] if dynamic else list(out.shape)}
    meta = ultralytics_metadata(names, imgsz, task, nms, dynamic=dynamic) if metadata is None else metadata
    return constant_model(path, "images", ishape, {"output0": out}, meta, oshape)


def mmdeploy_standin(path, dets: np.ndarray, labels: np.ndarray, input_hw=(640, 640), dynamic: bool = False,
                     output_names=("dets", "labels")) -> Path:
    """MMDeploy's end2end.onnx: ``input`` [1, 3, H, W] -> ``dets`` [1, N, 5] float32, ``labels`` [1, N] int64."""
    dets = np.asarray(dets, np.float32).reshape(1, -1, 5)
    labels = np.asarray(labels, np.int64).reshape(1, -1)
    ishape = ["batch", 3, "height", "width"] if dynamic else [1, 3, *input_hw]
    d, lab = output_names
    shapes = {d: ["batch", "num_dets", 5], lab: ["batch", "num_dets"]} if dynamic else None
    return constant_model(path, "input", ishape, {d: dets, lab: labels}, None, shapes)


def yolox_standin(path, raw: np.ndarray, input_size: int = 416) -> Path:
    """The official YOLOX interface: ``images`` [1, 3, S, S] -> ``output`` = ``raw`` [1, N, 5 + C]."""
    raw = np.asarray(raw, np.float32).reshape(1, -1, np.shape(raw)[-1])
    return constant_model(path, "images", [1, 3, input_size, input_size], {"output": raw})


# --- one stand-in of each kind, for the benchmark -------------------------------------------------------------

FRAME_HW = (576, 768)
PERSONS = ((100, 120, 180, 420), (300, 100, 390, 460), (520, 200, 600, 520), (650, 50, 760, 400),
           (20, 300, 90, 575))  # frame pixels, for the benchmark's stand-ins


def _yolox_raw(input_size: int, rng) -> np.ndarray:
    """PERSONS in the YOLOX layout (top-left letterbox), each in one anchor of every stride (NMS keeps one)."""
    sizes = [input_size // s for s in (8, 16, 32)]
    raw = np.zeros((sum(n * n for n in sizes), 85), np.float32)
    raw[:, 4] = rng.uniform(0, 0.05, len(raw))  # background objectness under any threshold
    raw[:, 5:] = rng.uniform(0, 1, (len(raw), 80))
    r = min(input_size / FRAME_HW[0], input_size / FRAME_HW[1])
    for x1, y1, x2, y2 in PERSONS:
        cx, cy, w, h = (x1 + x2) / 2 * r, (y1 + y2) / 2 * r, (x2 - x1) * r, (y2 - y1) * r
        offset = 0
        for s, n in zip((8, 16, 32), sizes):
            gx, gy = int(cx // s), int(cy // s)
            row = offset + gy * n + gx
            raw[row, :4] = [cx / s - gx, cy / s - gy, np.log(w / s), np.log(h / s)]
            raw[row, 4], raw[row, 5] = rng.uniform(0.5, 0.95), 1.0
            offset += n * n
    return raw


def _ultralytics_raw(input_hw, rng, nc: int = 80) -> np.ndarray:
    n = sum((input_hw[0] // s) * (input_hw[1] // s) for s in (8, 16, 32))
    out = np.zeros((4 + nc, n), np.float32)
    out[:4] = rng.uniform(20, 300, (4, n))
    out[4:] = rng.uniform(0, 0.05, (nc, n))  # background under any threshold
    r = min(input_hw[0] / FRAME_HW[0], input_hw[1] / FRAME_HW[1])
    top = round((input_hw[0] - round(FRAME_HW[0] * r)) / 2 - 0.1)
    left = round((input_hw[1] - round(FRAME_HW[1] * r)) / 2 - 0.1)
    cols = rng.choice(n, len(PERSONS) * 3, replace=False)
    for i, c in enumerate(cols):
        x1, y1, x2, y2 = PERSONS[i // 3]
        jitter = rng.normal(0, 2, 4)
        out[0, c], out[1, c] = (x1 + x2) / 2 * r + left + jitter[0], (y1 + y2) / 2 * r + top + jitter[1]
        out[2, c], out[3, c] = (x2 - x1) * r + jitter[2], (y2 - y1) * r + jitter[3]
        out[4, c] = rng.uniform(0.5, 0.95)
    return out[None]


def standin_paths(folder, seed: int = 0) -> dict[str, Path]:
    """One constant stand-in per kind (yolox@416, ultralytics@640, ultralytics-nms@640, rtmdet@640)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    r = min(640 / FRAME_HW[0], 640 / FRAME_HW[1])
    rows = np.zeros((300, 6), np.float32)
    dets = np.zeros((100, 5), np.float32)
    for i, (x1, y1, x2, y2) in enumerate(PERSONS):
        rows[i] = [x1 * r, y1 * r + 80, x2 * r, y2 * r + 80, 0.9 - 0.1 * i, 0]
        dets[i] = [x1 * r, y1 * r, x2 * r, y2 * r, 0.9 - 0.1 * i]
    labels = np.zeros(100, np.int64)
    labels[len(PERSONS):] = 56
    dets[len(PERSONS):20, :4] = [10, 10, 50, 50]
    dets[len(PERSONS):20, 4] = 0.5
    return {
        "yolox": yolox_standin(folder / "yolox_standin_416.onnx", _yolox_raw(416, rng), 416),
        "ultralytics": ultralytics_standin(folder / "ultralytics_standin_640.onnx", _ultralytics_raw((640, 640), rng)),
        "ultralytics-nms": ultralytics_standin(folder / "ultralytics_nms_standin_640.onnx", rows[None], nms=True),
        "rtmdet": mmdeploy_standin(folder / "rtmdet_standin_640.onnx", dets, labels),
    }


def time_pre_post(paths: dict[str, Path], frame: np.ndarray, runs: int = 50) -> dict[str, dict[str, float]]:
    """Median ms per frame of each kind: ``pre`` (letterbox + tensor: ``prepare``), ``net`` (the constant
    network call), ``post`` (decoding, NMS, clip: ``decode``) and ``total`` (``detector(frame)``)."""
    from runtime.detect.load import load_detector

    results = {}
    hw = frame.shape[:2]
    for kind, path in paths.items():
        det = load_detector(path, score_thr=0.1)
        det(frame)
        times = {"pre": [], "net": [], "post": [], "total": []}
        for _ in range(runs):
            t0 = time.perf_counter()
            feeds, ctx = det.prepare(frame)
            t1 = time.perf_counter()
            outs = det.session.run(det.output_names, feeds)
            t2 = time.perf_counter()
            det.decode(outs, ctx, hw)
            t3 = time.perf_counter()
            det(frame)
            t4 = time.perf_counter()
            for k, a, b in (("pre", t0, t1), ("net", t1, t2), ("post", t2, t3), ("total", t3, t4)):
                times[k].append((b - a) * 1e3)
        results[kind] = {k: round(float(np.median(v)), 3) for k, v in times.items()}
    return results


def person_heights_at(boxes_path: str | Path, frame_hw: tuple[int, int], sizes=(416, 320),
                      thresholds=(16, 24, 32)) -> dict[int, dict]:
    """What a smaller detector input does to the persons of a clip: each reference box (e.g. bench.bg_boxes'
    on vtest.avi) scaled by the YOLOX letterbox ratio min(S / h, S / w) of each input size S, and the share of
    boxes whose height in the network's input falls below each threshold (pixels). A stand-in network has no
    recall, so this is the geometric side of the 320-vs-416 question: small persons are the ones a nano
    detector misses first (docs/cpu_paths.md, bench/README.md "AVX2 host")."""
    import json

    heights = np.array([b[3] - b[1] for line in Path(boxes_path).read_text().splitlines() if line.strip()
                        for b in json.loads(line)["boxes"]], np.float64)
    out = {}
    for s in sizes:
        r = min(s / frame_hw[0], s / frame_hw[1])
        h = heights * r
        out[int(s)] = {"ratio": round(r, 4), "boxes": int(len(h)), "median_px": round(float(np.median(h)), 1),
                       "below": {int(t): round(float((h < t).mean()), 4) for t in thresholds}}
    return out


def main(argv=None) -> int:
    import json
    import sys

    from runtime.errors import CommandParser, UsageError

    ap = CommandParser(prog="python -m bench.detector_standins",
                       description="person heights in the detector's input at each size (see person_heights_at)")
    ap.add_argument("--boxes", type=Path, required=True, help="reference boxes, JSON lines (bench.bg_boxes)")
    ap.add_argument("--frame-hw", default="576,768", help="frame height,width of the clip (default vtest's)")
    ap.add_argument("--sizes", default="416,320")
    a = ap.parse_args(argv)
    try:
        hw = tuple(int(v) for v in a.frame_hw.split(","))
        sizes = [int(v) for v in a.sizes.split(",")]
    except ValueError:
        raise UsageError(f"--frame-hw and --sizes take comma-separated integers, got {a.frame_hw!r}, "
                         f"{a.sizes!r}") from None
    json.dump(person_heights_at(a.boxes, hw, sizes), sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    import sys

    from runtime.errors import guarded_main

    sys.exit(guarded_main(main))
