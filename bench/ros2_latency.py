"""``python -m bench.ros2_latency``: what the live node adds to the pipeline's latency, and how it holds under overload.

    python -m bench.ros2_latency --model parthoe_s.onnx [--persons 1 5] [--rates 15 30] [--seconds 8]

Per person count (1 and 5 walkers drawn on a 640 x 480 frame, boxes given as ``boxes_file``: a robot's own
detector; camera 1.5 m high, following the nearest person):

1. **Without ROS**, in this process: the same Pipeline (same parameters, built by the node's own
   ``read_parameters`` path) fed the same raw ``bgr8`` bytes at the rate: decode (runtime/ros/node_io.py), process,
   and the node's messages made and serialised (``node_io.outputs`` + ``messages.serialize``). Latency = the
   frame's tick to the end of that work. A frame whose tick passed while the previous one ran is dropped,
   as the node's latest-frame worker does.
2. **With ROS**: ``hoe-ros2`` in its own process (own ``ROS_DOMAIN_ID``, shared-memory transport); this
   process publishes ``sensor_msgs/Image`` at the rate, each stamped with the wall clock at publishing, and
   subscribes to ``follow_target``: latency = its arrival here minus the image's stamp (image stamp to
   follow_target publish, plus the delivery back). ``results`` (published last) is recorded too.
3. **Overload**: the same node fed at twice the rate it sustains (1 / the mean time of step 1): the latency
   must stay bounded (the worker never queues) and the dropped count is reported (the node's /diagnostics).

The node's overhead is reported as the ratio of the p50s (and p99s) of 2 and 1, at the same rate; the goal is
under 1.1x. CPU model, ISA flags and the load average before and after are printed with the figures (two
cores shared with other programs make every figure an upper bound). Exit 0; 1 when rclpy is missing.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

from runtime.errors import CommandParser, guarded_main

HW = (480, 640)
# Fast DDS's shared-memory segment is 512 KB by default, smaller than one 921 KB VGA bgr8 image: measured here,
# 39 of 90 such images sent at 30 Hz arrived with it (90 of 90 at 320 x 240), 90 of 90 with a 16 MB segment in
# the PUBLISHER's participant (the subscriber's does not matter). docs/robot_outputs.md gives the profile.
SHM_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_large</transport_id>
      <type>SHM</type>
      <segment_size>{size}</segment_size>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="shm_large" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>shm_large</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""
K = [525.0, 0.0, 320.0, 0.0, 525.0, 240.0, 0.0, 0.0, 1.0]
PARAMS = {"camera_height": 1.5, "camera_pitch_deg": 5.0, "follow": "behind"}


def person_boxes(n: int, i: int) -> list[list[float]]:
    """n walkers, each moving 2 px a frame, feet on the lower half of the frame."""
    out = []
    for k in range(n):
        x = 40 + 110 * k + (2 * i) % 60
        y2 = 360 + 20 * (k % 3)
        out.append([float(x), float(y2 - 170), float(x + 60), float(y2), 0.95])
    return out


def frame_image(n: int, i: int) -> np.ndarray:
    img = np.full((*HW, 3), 70, np.uint8)
    for x1, y1, x2, y2, _ in person_boxes(n, i):
        cv2.rectangle(img, (int(x1), int(y1)), (int(x2), int(y2)), (190, 170, 150), -1)
        cv2.rectangle(img, (int(x1) + 15, int(y1) + 5), (int(x2) - 15, int(y1) + 35), (90, 120, 220), -1)
    return img


def write_boxes(path: Path, n: int, frames: int) -> Path:
    path.write_text("".join(json.dumps({"frame": i, "boxes": person_boxes(n, i)}) + "\n" for i in range(frames)))
    return path


def pct(v: list[float]) -> tuple[float, float]:
    if not v:
        return float("nan"), float("nan")
    a = np.array(v) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


# ------------------------------------------------------------------------------------------ without ROS


def baseline(model: str, boxes: Path, n: int, rate: float, seconds: float) -> dict:
    """Step 1 of the module docstring: latencies (s), processed and dropped counts, mean work time."""
    from runtime.pipeline import Pipeline
    from runtime.robot.camera import CameraIntrinsics
    from runtime.ros import messages as rm
    from runtime.ros import node_io as io
    from runtime.ros.node_params import StaticParameters, read_parameters, robot_stage

    s = read_parameters(StaticParameters({"model": model, "boxes_file": str(boxes), "fps": float(rate), **PARAMS}))
    pipe = Pipeline(s.model, s.people, device=s.device, config=s.config, warn_untrained=False)
    pipe.warmup(HW)
    pipe.robot = robot_stage(s, CameraIntrinsics(HW[1], HW[0], K[0], K[4], K[2], K[5]))
    period = 1.0 / rate
    count = int(seconds * rate)
    images = [frame_image(n, i).tobytes() for i in range(min(count, 60))]
    lat, work, dropped, index = [], [], 0, 0
    start = time.monotonic() + 0.2
    for i in range(count):
        tick = start + i * period
        now = time.monotonic()
        if now > tick + period:  # its successor is due too: the latest-frame rule drops this one
            dropped += 1
            continue
        if now < tick:
            time.sleep(tick - now)
        msg = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=i // 1000, nanosec=0), frame_id="cam"),
                              encoding="bgr8", width=HW[1], height=HW[0], step=HW[1] * 3, is_bigendian=0,
                              data=images[i % len(images)])
        t0 = time.monotonic()
        frame = io.image_to_frame(msg, False, i, 0, "bench")
        result = pipe.process(frame)
        for _, m in io.outputs(result, "base_link", {"follow_target", "results"}):  # what the client subscribes
            rm.serialize(m)
        done = time.monotonic()
        work.append(done - t0)
        lat.append(done - tick)
        index += 1
    return {"lat": lat, "processed": index, "dropped": dropped, "work_mean_s": float(np.mean(work)) if work else 0.0}


# ------------------------------------------------------------------------------------------ with ROS


def ros_run(client, node_log, n: int, rate: float, seconds: float, first_index: int) -> dict:
    """Step 2 (or 3 at an overload rate): publish at ``rate`` for ``seconds``; latencies from the stamps."""
    from sensor_msgs.msg import Image
    from std_msgs.msg import Header

    period = 1.0 / rate
    count = int(seconds * rate)
    images = [frame_image(n, first_index + i).tobytes() for i in range(min(count, 60))]
    sent_stamps = set()
    c0 = {k: client.count(k) for k in ("follow_target", "results")}
    start = time.monotonic() + 0.2
    for i in range(count):
        tick = start + i * period
        now = time.monotonic()
        if now < tick:
            time.sleep(tick - now)
        stamp = time.time_ns()
        h = Header(frame_id="camera_optical")
        h.stamp.sec, h.stamp.nanosec = divmod(stamp, 1_000_000_000)
        client.image_pub.publish(Image(header=h, height=HW[0], width=HW[1], encoding="bgr8", is_bigendian=0,
                                       step=HW[1] * 3, data=images[i % len(images)]))
        sent_stamps.add(stamp)
    time.sleep(1.0)  # the last frames' outputs
    out = {"sent": count}
    for topic in ("follow_target", "results"):
        with client._lock:
            got = client.got[topic][c0[topic]:]
        if topic == "results":  # no header: matched by arrival order, stamps from the node's diagnostics below
            out["results"] = len(got)
            continue
        lat = [(t - (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)) / 1e9 for t, m in got
               if m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec in sent_stamps]
        out["lat"] = lat
    return out


def diag_values(client) -> dict:
    msgs = client.messages("/diagnostics")
    return {kv.key: kv.value for kv in msgs[-1].status[0].values} if msgs else {}


def counts(client) -> tuple[int, int, int]:
    """(received, processed, dropped) so far, from the node's last diagnostics."""
    v = diag_values(client)
    return tuple(int(v.get(k, 0)) for k in ("frames_received", "frames_processed", "frames_dropped"))


def main(argv=None) -> int:
    p = CommandParser(prog="python -m bench.ros2_latency", description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True, help="Part-HOE ONNX model")
    p.add_argument("--persons", type=int, nargs="+", default=[1, 5])
    p.add_argument("--rates", type=float, nargs="+", default=[15.0, 30.0])
    p.add_argument("--seconds", type=float, default=8.0, help="per rate (default 8)")
    p.add_argument("--threads", type=int, default=0, help="the node's threads parameter (0 = one per core)")
    p.add_argument("--shm-segment-mb", type=int, default=16,
                   help="Fast DDS shared-memory segment of the publishing side (0 = Fast DDS's 512 KB default)")
    args = p.parse_args(argv)
    try:
        import rclpy  # noqa: F401
    except ImportError:
        print("error: bench.ros2_latency needs rclpy: pip install 'parthoe-edge[ros2]'", file=sys.stderr)
        return 1
    from bench.ros2.harness import ROS_ENV, Client, log_text, new_domain, start_node, stop_node

    os.environ.update(ROS_ENV)  # this process's participant on the node's transport (shared memory, localhost)

    from bench.latency.machine import loadavg, machine_info

    info = machine_info()
    print(f"cpu: {info.get('cpu')}, {info.get('cpus')} cores, ISA {' '.join(info.get('isa', []))}; "
          f"load before {loadavg()}")
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="ros2_latency_"))
    if args.shm_segment_mb > 0:  # before any participant exists (the client's, the node's)
        profile = tmp / "fastdds_shm.xml"
        profile.write_text(SHM_PROFILE.format(size=args.shm_segment_mb << 20))
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    print(f"Fast DDS shared-memory segment: {args.shm_segment_mb or 0.5} MB")
    for n in args.persons:
        boxes = write_boxes(tmp / f"boxes_{n}.jsonl", n, 20000)
        base = {rate: baseline(args.model, boxes, n, rate, args.seconds) for rate in args.rates}
        domain = new_domain()
        node = start_node(domain, {"model": args.model, "boxes_file": boxes, "threads": args.threads,
                                   "fps": float(args.rates[0]), **PARAMS})
        client = Client(domain, outputs={"follow_target", "results", "/diagnostics"})
        try:
            if not client.wait_connected(90):
                print(f"error: the node did not come up: {log_text(node)[-500:]}", file=sys.stderr)
                return 1
            for _ in range(3):
                client.info_pub.publish(client.camera_info_msg(0, K, HW[1], HW[0]))
                time.sleep(0.1)
            index = 0
            ros_run(client, node, n, args.rates[0], 2.0, index)  # warm-up: first frames, tracks confirmed
            index += int(2.0 * args.rates[0])
            for rate in args.rates:
                d0 = counts(client)
                r = ros_run(client, node, n, rate, args.seconds, index)
                index += r["sent"]
                time.sleep(1.1)
                dropped = tuple(b - a for a, b in zip(d0, counts(client)))
                b = base[rate]
                rows.append((n, f"{rate:.0f} Hz", pct(b["lat"]), b["dropped"], pct(r["lat"]), len(r["lat"]), dropped,
                             r["sent"]))
            over = 2.0 / max(base[args.rates[0]]["work_mean_s"], 1e-3)
            d0 = counts(client)
            r = ros_run(client, node, n, over, args.seconds, index)
            time.sleep(1.1)
            dropped = tuple(b - a for a, b in zip(d0, counts(client)))
            rows.append((n, f"2x = {over:.0f} Hz", (float("nan"), float("nan")), None, pct(r["lat"]), len(r["lat"]),
                         dropped, r["sent"]))
        finally:
            stop_node(node)
            client.close()
    print(f"load after {loadavg()}")
    print("| persons | input | no ROS p50 / p99 ms | no ROS dropped | node p50 / p99 ms | ratio p50 / p99 | "
          "follow_target msgs | sent / node received / processed / dropped |")
    print("|---|---|---|---|---|---|---|---|")
    for n, rate, (b50, b99), bdrop, (r50, r99), got, dropped, sent in rows:
        ratio = f"{r50 / b50:.2f} / {r99 / b99:.2f}" if b50 == b50 else "-"
        print(f"| {n} | {rate} | {b50:.1f} / {b99:.1f} | {'-' if bdrop is None else bdrop} | {r50:.1f} / {r99:.1f} | "
              f"{ratio} | {got} | {sent} / {dropped[0]} / {dropped[1]} / {dropped[2]} |")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    sys.exit(guarded_main(main))
