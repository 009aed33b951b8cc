"""A seeded simulation of the paper's robot-person-following (RPF) experiment (paper §III-D and §IV-D).

Why: the paper reports that feeding Part-HOE (with its confidence) into the RPF loop lowers the absolute
trajectory error (ATE) of following in front / behind at 1 m, against the traditional system that takes the
person's heading from their walking direction. The real experiment needs a robot; this reproduces its
mechanism: which orientation source keeps the robot at the ideal following pose.

World (metres, radians, x/y on the floor, yaw counter-clockwise). Per scenario the person walks a scripted
path (walk and turn; stop and spin in place; walk backward) at ``rate_hz`` frames per second. Each frame:

1. the ATE sample: distance from the robot to the ideal following pose of this frame,
   ``runtime.robot.follow.follow_pose(person, true heading, 1 m, mode)`` (the paper's eq. 7 / 8);
2. the orientation source gives the person's heading (or nothing, and the last one is held);
3. the robot moves toward ``follow_pose(person, estimated heading)`` with a bounded controller.

The person's position is exact for every source (a leg tracker in the paper; ``position="exact"``), so the
sources differ only in orientation. With ``position="depth"`` (``--positions exact depth``) the robot sees
the person's position as an RGB-D camera on it would (``bench.worlds.following.DepthPosition``: docs/depth.md's
noise model, 1-sigma ``--depth-noise`` x distance^2 along the viewing ray): the target pose, the feedforward
velocity and the velocity source all use that position, while the ATE is still measured against the true
person. Sources:

- ``perfect``: the true heading (the ATE left is the controller's own lag);
- ``velocity``: the direction of the person's recent displacement, held while they stand (the traditional
  system: blind to spinning in place, 180 degrees wrong when walking backward);
- ``hoe_raw``: a per-frame HOE: the MEBOW angle the robot's camera would see, plus Gaussian noise; some
  frames are outliers (front/back flips of 180 degrees or random angles) that carry low confidence, and
  bursts of frames are occluded (no estimate, the last is held). The angle goes through
  ``runtime.robot.follow.hoe_to_robot_yaw`` exactly as the runtime's output would;
- ``hoe_gate``: the same stream through ``runtime.heading.temporal.ConfidenceGate`` (the most confident of the last
  5 frames, low-confidence ones dropped; the paper's rule);
- ``hoe_gate_kalman``: the same stream through ``runtime.heading.temporal.TrackSmoother`` (gate + circular Kalman,
  coasting through occlusions).
- ``hoe_filter``: the same stream through the runtime's default heading filter
  (``runtime.heading.temporal_filters``, ``PipelineConfig.temporal``), every frame, no minimum confidence.

Recorded mode (``--recorded RECORD.json ...``): instead of the noise model, the HOE stream is a real model's
outputs on a rendered clip, as ``python -m bench.temporal`` recorded them through the pipeline (one record
per repeat): each frame's error against the clip's ground truth, its confidence and its 72-bin
distribution (turned with the angle, ``bench.worlds.following.shifted_probs``), and no estimate where the model gave
none. The errors are then the model's own, with whatever its confidence says about them, rather than a noise
model in which every outlier has a low confidence by construction. The rate is the clip's frame rate.

Every source of one scenario and repeat sees the same random draws, so their differences are not luck.
The headings are filtered in the world frame, so the robot's own rotation is not mistaken for the person's.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from bench.worlds.following import (
    POSITIONS,
    SCENARIOS,
    Controller,
    DepthPosition,
    Frame,
    GateConfig,
    HoeNoise,
    HoeStream,
    PersonPath,
    camera_angle_deg,
    hoe_stream,
    make_source,
    person_path,
    recorded_stream,
    shifted_probs,
)
from runtime.errors import CommandParser, HoeError, guarded_main
from runtime.geometry import wrap_pi
from runtime.robot.follow import follow_pose, hoe_to_robot_yaw

SOURCES = ("perfect", "velocity", "hoe_raw", "hoe_gate", "hoe_gate_kalman", "hoe_filter")
DEFAULT_CONTROLLER = Controller()  # both frozen: safe to share as defaults
DEFAULT_GATE = GateConfig()
MODES = ("behind", "front")


# --------------------------------------------------------------------------------------------------
# One run and the whole study
# --------------------------------------------------------------------------------------------------


@dataclass
class Trajectory:
    """One source following one person path in one mode."""

    robot: np.ndarray  # (K, 3) x, y, yaw at each frame (before reacting to it)
    ideal: np.ndarray  # (K, 3) the ideal following pose from the true heading
    heading: np.ndarray  # (K,) the heading the source gave (held), radians
    error_m: np.ndarray  # (K,) robot-to-ideal distance
    person_dist_m: np.ndarray  # (K,) robot-to-person distance (the target is 1 m)

    @property
    def ate_m(self) -> float:
        """Absolute trajectory error: RMSE of the robot position against the ideal following position."""
        return float(np.sqrt(np.mean(self.error_m ** 2)))


def simulate(person: PersonPath, stream: HoeStream, source_name: str, mode: str, rate_hz: float,
             controller: Controller = DEFAULT_CONTROLLER, gate: GateConfig = DEFAULT_GATE,
             distance: float = 1.0, depth: DepthPosition | None = None) -> Trajectory:
    """Run one source in one mode. The robot starts at the ideal pose; every source starts from the true
    heading (the person is first seen from a known pose). ``depth``: the robot sees the person's position
    through this model (None: exactly)."""
    dt = 1.0 / rate_hz
    source = make_source(source_name, rate_hz, gate, stream.bin_offset_deg)
    n = len(person)
    robot = np.zeros((n, 3))
    ideal = np.zeros((n, 3))
    heading = np.zeros(n)
    pose = follow_pose(person.x[0], person.y[0], person.heading[0], distance, mode)
    held = float(person.heading[0])
    seen_xy = []  # the positions the robot measured
    for k in range(n):
        px, py, th = float(person.x[k]), float(person.y[k]), float(person.heading[k])
        ideal[k] = follow_pose(px, py, th, distance, mode)
        robot[k] = pose
        mx, my = (px, py) if depth is None else depth.measure((px, py), (pose[0], pose[1]), stream.depth_normal[k])
        seen_xy.append((mx, my))
        hoe, probs = None, None
        if not stream.occluded[k]:
            bearing = math.atan2(py - pose[1], px - pose[0]) - pose[2]
            seen = camera_angle_deg(th - pose[2], bearing)
            hoe = hoe_to_robot_yaw((seen + stream.error_deg[k]) % 360.0, bearing) + pose[2]
            if stream.probs is not None:  # the model's distribution, turned so its own angle lands on hoe
                probs = shifted_probs(stream.probs[k], math.degrees(hoe) - stream.model_deg[k])
        est = source.update(Frame(k, (mx, my), th, hoe, float(stream.confidence[k]), probs))
        if est is not None:
            held = est
        heading[k] = held
        target = follow_pose(mx, my, held, distance, mode)
        # the person's velocity over the last frame, as the robot measures it
        vel = (0.0, 0.0) if k == 0 else ((mx - seen_xy[-2][0]) / dt, (my - seen_xy[-2][1]) / dt)
        pose = controller.step(tuple(pose), tuple(target), dt, vel)
    err = np.hypot(robot[:, 0] - ideal[:, 0], robot[:, 1] - ideal[:, 1])
    dist = np.hypot(robot[:, 0] - person.x, robot[:, 1] - person.y)
    return Trajectory(robot, ideal, heading, err, dist)


@dataclass
class SimConfig:
    seed: int = 0
    rate_hz: float = 25.0
    repeats: int = 3
    max_steps: int | None = None  # cut every scenario to this many frames (quick runs)
    distance: float = 1.0
    scenarios: tuple[str, ...] = tuple(SCENARIOS)
    positions: tuple[str, ...] = ("exact",)  # where the robot's view of the person's position comes from
    depth_noise_k: float = 0.01  # 1/m: DepthPosition's noise_k for position "depth"
    noise: HoeNoise = field(default_factory=HoeNoise)
    controller: Controller = field(default_factory=Controller)
    gate: GateConfig = field(default_factory=GateConfig)
    recorded: tuple[str, ...] = ()  # bench.temporal record files: real model outputs instead of the noise model


@dataclass
class Row:
    scenario: str
    mode: str
    source: str
    ate_m: float  # mean over repeats
    ate_runs_m: list[float]
    max_error_m: float  # over all repeats
    heading_mae_deg: float  # of the held heading against the truth, mean over frames and repeats
    min_person_dist_m: float  # closest approach to the person over all repeats (ATE does not show this)
    position: str = "exact"  # the person's position as the robot saw it: "exact" or "depth"


def run_study(cfg: SimConfig) -> tuple[list[Row], dict]:
    """Every scenario x mode x source, ``cfg.repeats`` times. Returns the rows and, for the plot, the
    trajectories of the first repeat keyed (scenario, mode, source) plus the person paths."""
    if not (cfg.rate_hz > 0 and math.isfinite(cfg.rate_hz)):
        raise HoeError(f"--rate must be a positive number of frames per second, got {cfg.rate_hz}")
    if cfg.repeats < 1:
        raise HoeError(f"--repeats must be at least 1, got {cfg.repeats}")
    if cfg.max_steps is not None and cfg.max_steps < 2:
        raise HoeError(f"--max-steps must be at least 2, got {cfg.max_steps}")
    unknown = [s for s in cfg.scenarios if s not in SCENARIOS]
    if unknown:
        raise HoeError(f"unknown scenario {unknown[0]!r}: use some of {', '.join(SCENARIOS)}")
    if not cfg.positions or any(p not in POSITIONS for p in cfg.positions):
        raise HoeError(f"--positions must be some of {', '.join(POSITIONS)}, got {list(cfg.positions)}")
    if not (math.isfinite(cfg.depth_noise_k) and cfg.depth_noise_k >= 0):
        raise HoeError(f"--depth-noise must be a non-negative number (1/m), got {cfg.depth_noise_k}")
    rows: list[Row] = []
    first: dict = {"person": {}, "runs": {}}
    records = [load_record(p) for p in cfg.recorded]
    for si, name in enumerate(cfg.scenarios):
        person = person_path(SCENARIOS[name], cfg.rate_hz, cfg.max_steps)
        first["person"][name] = person
        if records:
            streams = [recorded_stream(len(person), **{k: v for k, v in rec.items() if k != "rate_hz"})
                       for rec in records]
        else:
            streams = [hoe_stream(len(person), cfg.rate_hz, cfg.noise, np.random.default_rng([cfg.seed, si, r]))
                       for r in range(cfg.repeats)]
        for position in cfg.positions:
            depth = DepthPosition(cfg.depth_noise_k) if position == "depth" else None
            for mode in MODES:
                for source in SOURCES:
                    trajs = [simulate(person, st, source, mode, cfg.rate_hz, cfg.controller, cfg.gate,
                                      cfg.distance, depth) for st in streams]
                    if position == cfg.positions[0]:
                        first["runs"][(name, mode, source)] = trajs[0]
                    herr = [np.abs(np.degrees([wrap_pi(a) for a in tr.heading - person.heading])) for tr in trajs]
                    rows.append(Row(name, mode, source, float(np.mean([t.ate_m for t in trajs])),
                                    [round(t.ate_m, 4) for t in trajs], float(max(t.error_m.max() for t in trajs)),
                                    float(np.mean(np.concatenate(herr))),
                                    float(min(t.person_dist_m.min() for t in trajs)), position))
    return rows, first


def load_record(path: str | Path) -> dict:
    """A bench.temporal record file (in its clip folder, next to gt.json) -> recorded_stream's arguments for
    the frames where the figure is visible and reported, the first person (the benchmark's scoring rule)."""
    path = Path(path)
    try:
        rec = json.loads(path.read_text())
        gt = {g["frame"]: g for g in json.loads((path.parent / "gt.json").read_text())["frames"]}
    except (OSError, ValueError, KeyError) as e:
        raise HoeError(f"{path}: not a bench.temporal record next to its clip's gt.json ({e})") from None
    gts, ests, confs, probs = [], [], [], []
    bins = int(rec["bins"])
    for fr in rec["frames"]:
        g = gt.get(fr["frame"])
        if g is None or g["box"] is None or not fr["persons"]:
            continue
        q = fr["persons"][0]
        gts.append(g["deg"])
        ests.append(np.nan if q["cont"] is None else q["cont"])
        confs.append(np.nan if q["conf"] is None else q["conf"])
        probs.append(np.full(bins, 1.0 / bins) if q["probs"] is None else q["probs"])
    if not gts:
        raise HoeError(f"{path}: no frame with a reported person")
    return {"gt_deg": gts, "est_deg": ests, "confidence": confs, "probs": probs,
            "bin_offset_deg": float(rec["bin_offset_deg"]), "rate_hz": float(rec["fps"])}


def format_table(rows: list[Row], cfg: SimConfig, value: str = "ate_m", unit: str = "m", digits: int = 3) -> str:
    many = len(cfg.positions) > 1
    lines = [f"{'scenario':<15}{'mode':<8}" + (f"{'position':<10}" if many else "")
             + "".join(f"{s:>17}" for s in SOURCES)]
    by_key = {(r.scenario, r.mode, r.source, r.position): r for r in rows}
    for name in cfg.scenarios:
        for mode in MODES:
            for pos in cfg.positions:
                cells = "".join(f"{getattr(by_key[(name, mode, s, pos)], value):>17.{digits}f}" for s in SOURCES)
                lines.append(f"{name:<15}{mode:<8}" + (f"{pos:<10}" if many else "") + cells)
    title = {"ate_m": f"ATE ({unit}), mean of {cfg.repeats} run(s)",
             "heading_mae_deg": f"heading MAE ({unit}), mean of {cfg.repeats} run(s)",
             "min_person_dist_m": f"closest approach to the person ({unit}), min of {cfg.repeats} run(s)"}[value]
    return f"{title}, seed {cfg.seed}, {cfg.rate_hz:g} Hz\n" + "\n".join(lines)


def plot_trajectories(first: dict, cfg: SimConfig, path: str | Path) -> None:
    """PNG, one row per scenario: the floor plan of each mode (person, ideal following path, each source's
    robot) and, per mode, each source's distance to the ideal pose over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_rows = len(cfg.scenarios)
    fig, axes = plt.subplots(n_rows, 2 * len(MODES), figsize=(5.2 * 2 * len(MODES), 4.0 * n_rows), squeeze=False)
    colours = {"perfect": "tab:green", "velocity": "tab:red", "hoe_raw": "tab:orange", "hoe_gate": "tab:blue",
               "hoe_gate_kalman": "tab:purple", "hoe_filter": "tab:brown"}
    for i, name in enumerate(cfg.scenarios):
        person = first["person"][name]
        for j, mode in enumerate(MODES):
            ax = axes[i][j]
            ax.plot(person.x, person.y, "k-", lw=2.5, label="person")
            step = max(1, len(person) // 25)
            ax.quiver(person.x[::step], person.y[::step], np.cos(person.heading[::step]),
                      np.sin(person.heading[::step]), color="k", width=0.004, scale=25, alpha=0.6)
            ideal = first["runs"][(name, mode, "perfect")].ideal
            ax.plot(ideal[:, 0], ideal[:, 1], "--", color="0.5", lw=1.5, label="ideal following pose")
            err_ax = axes[i][len(MODES) + j]
            for source in SOURCES:
                tr = first["runs"][(name, mode, source)]
                ax.plot(tr.robot[:, 0], tr.robot[:, 1], "-", color=colours[source], lw=1.0,
                        label=f"{source} (ATE {tr.ate_m:.2f} m)")
                err_ax.plot(person.t, tr.error_m, "-", color=colours[source], lw=1.0, label=source)
            ax.set_title(f"{name}, follow {mode}: floor plan (m)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
            err_ax.set_title(f"{name}, follow {mode}: distance to the ideal pose")
            err_ax.set_xlabel("time (s)")
            err_ax.set_ylabel("m")
            err_ax.grid(alpha=0.3)
            err_ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Robot-person following at {cfg.distance:g} m (seed {cfg.seed}, run 1 of {cfg.repeats}, "
                 f"{cfg.rate_hz:g} Hz)")
    fig.tight_layout()
    try:
        fig.savefig(str(path), dpi=90)
    except OSError as e:
        raise HoeError(f"cannot write plot {path}: {e.strerror or e}") from None
    finally:
        plt.close(fig)


def report_json(rows: list[Row], cfg: SimConfig) -> dict:
    c = asdict(cfg)
    c["scenarios"] = {name: [asdict(s) for s in SCENARIOS[name]] for name in cfg.scenarios}
    return {"config": c, "sources": list(SOURCES), "modes": list(MODES),
            "results": [{**asdict(r), "ate_m": round(r.ate_m, 4), "max_error_m": round(r.max_error_m, 4),
                         "heading_mae_deg": round(r.heading_mae_deg, 2),
                         "min_person_dist_m": round(r.min_person_dist_m, 4)} for r in rows]}


def parse_args(argv=None) -> argparse.Namespace:
    p = CommandParser(prog="python -m bench.rpf_sim",
                                description="Simulated robot-person following: ATE per orientation source.")
    p.add_argument("--json", help="write the results here")
    p.add_argument("--plot", help="write a PNG of the trajectories here")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=25.0, help="frames per second (default 25, the paper's model)")
    p.add_argument("--repeats", type=int, default=3, help="runs per scenario with different draws (default 3)")
    p.add_argument("--max-steps", type=int, default=None, help="cut each scenario to this many frames (quick)")
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    p.add_argument("--positions", nargs="+", default=["exact"], choices=list(POSITIONS),
                   help="the person's position as the robot sees it: exact (default) and/or depth (an RGB-D camera)")
    p.add_argument("--depth-noise", type=float, default=0.01, metavar="K",
                   help="depth positions: 1-sigma K * distance^2 along the viewing ray (1/m; default 0.01)")
    p.add_argument("--recorded", nargs="+", default=[], metavar="RECORD",
                   help="bench.temporal record files (one per repeat): a real model's outputs instead of the "
                        "noise model; the rate becomes the clips' frame rate")
    return p.parse_args(argv)


def _main(argv) -> int:
    args = parse_args(argv)
    rate, repeats = args.rate, args.repeats
    if args.recorded:
        rates = {load_record(p)["rate_hz"] for p in args.recorded}
        if len(rates) != 1:
            raise HoeError(f"--recorded files must share one frame rate, got {sorted(rates)}")
        rate, repeats = rates.pop(), len(args.recorded)
    cfg = SimConfig(seed=args.seed, rate_hz=rate, repeats=repeats, max_steps=args.max_steps,
                    scenarios=tuple(args.scenarios), positions=tuple(dict.fromkeys(args.positions)),
                    depth_noise_k=args.depth_noise, recorded=tuple(args.recorded))
    rows, first = run_study(cfg)
    print(format_table(rows, cfg))
    print()
    print(format_table(rows, cfg, "heading_mae_deg", "deg", 1))
    print()
    print(format_table(rows, cfg, "min_person_dist_m", "m", 2))
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(report_json(rows, cfg), indent=2) + "\n")
        except OSError as e:
            raise HoeError(f"cannot write {args.json}: {e.strerror or e}") from None
    if args.plot:
        plot_trajectories(first, cfg, args.plot)
    return 0


def main(argv=None) -> int:
    """Exit codes: runtime/errors.py (0 done, 1 a user error, 2 bad usage)."""
    return guarded_main(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
