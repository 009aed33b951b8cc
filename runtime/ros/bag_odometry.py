"""The robot's odometry from a bag (``hoe-infer --bag ... --odom-topic /odom``): its planar pose at each colour
frame's stamp, for the walking cue (runtime/robot/walking.py), which needs the robot's own motion taken out.

Reads a ``nav_msgs/msg/Odometry`` topic on its own reader of the bag, all of it when the bag opens (odometry is
small: 60,000 messages of a ten-minute recording at 100 Hz are a few megabytes), as arrays of stamp, x, y, yaw:

- the pose is ``pose.pose`` (the base's pose in the odometry frame, ``header.frame_id``, usually ``odom``);
  x, y its position, yaw = atan2(2 (w z + x y), 1 - 2 (y^2 + z^2)) of its orientation quaternion (the rotation
  about the vertical of a ZYX roll-pitch-yaw decomposition, REP-103);
- the stamp is the header's, or the log time for a topic whose first header stamp is zero (the rule the
  colour and depth topics follow, so all three are compared on the same clock);
- ``pose_at(t)``: linear interpolation between the two poses around t (yaw along the shorter arc) when they
  are at most ``max_gap_ns`` apart, else the nearest pose within ``tolerance_ns``, else None (the frame has no
  odometry, and gives the walking cue no positions).

Refused while opening, one ``HoeError`` line each: a topic the bag does not have (the bag's Odometry topics are
listed), a topic of another type, one without messages or with a message that cannot be read, a quaternion
that is not finite, and odometry whose stamps do not overlap the colour frames' at all.
"""
from __future__ import annotations

import math

import numpy as np

from runtime.errors import HoeError, first_line
from runtime.types import PlanarPose

ODOMETRY = "nav_msgs/msg/Odometry"
MAX_GAP_NS = 250_000_000  # interpolate across at most 0.25 s between odometry messages
TOLERANCE_NS = 50_000_000  # else the nearest pose within 50 ms


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (radians, counter-clockwise about +z) of a unit quaternion: the module docstring's formula."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def odometry_pose(msg) -> PlanarPose | None:
    """The planar pose of a nav_msgs/Odometry message (rosbags' or rclpy's: the same fields), None when its
    position or quaternion is not finite or the quaternion is zero."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    vals = (float(p.x), float(p.y), float(q.x), float(q.y), float(q.z), float(q.w))
    if not all(math.isfinite(v) for v in vals) or not any(vals[2:]):
        return None
    return PlanarPose(vals[0], vals[1], quaternion_yaw(*vals[2:]))


class OdometryTrack:
    """Every pose of one odometry topic, in stamp order (see the module docstring)."""

    def __init__(self, stamps_ns, x, y, yaw, max_gap_ns: int = MAX_GAP_NS, tolerance_ns: int = TOLERANCE_NS):
        order = np.argsort(np.asarray(stamps_ns, np.int64), kind="stable")
        self.t = np.asarray(stamps_ns, np.int64)[order]
        self.x = np.asarray(x, np.float64)[order]
        self.y = np.asarray(y, np.float64)[order]
        self.yaw = np.asarray(yaw, np.float64)[order]
        self.max_gap, self.tol = int(max_gap_ns), int(tolerance_ns)

    def __len__(self) -> int:
        return len(self.t)

    def pose_at(self, stamp_ns: int) -> PlanarPose | None:
        n = len(self.t)
        if n == 0:
            return None
        i = int(np.searchsorted(self.t, stamp_ns))  # t[i - 1] < stamp <= t[i]
        if 0 < i < n and self.t[i] - self.t[i - 1] <= self.max_gap:
            a, b = i - 1, i
            f = (stamp_ns - self.t[a]) / max(int(self.t[b] - self.t[a]), 1)
            dyaw = (self.yaw[b] - self.yaw[a] + math.pi) % (2 * math.pi) - math.pi
            return PlanarPose(float(self.x[a] + f * (self.x[b] - self.x[a])),
                              float(self.y[a] + f * (self.y[b] - self.y[a])), float(self.yaw[a] + f * dyaw))
        near = [j for j in (i - 1, i) if 0 <= j < n]
        j = min(near, key=lambda k: abs(int(self.t[k]) - stamp_ns))
        if abs(int(self.t[j]) - stamp_ns) > self.tol:
            return None
        return PlanarPose(float(self.x[j]), float(self.y[j]), float(self.yaw[j]))


def read_odometry(reader, by_topic: dict, topic: str, where: str, stamp_ns) -> OdometryTrack:
    """The topic's poses from an open rosbags reader (``by_topic``: its connections by topic name; ``stamp_ns``:
    the function the bag source times its messages by, (msg, log_ns, use_log) -> ns)."""
    if topic not in by_topic:
        found = sorted(t for t, cs in by_topic.items() if cs[0].msgtype == ODOMETRY)
        raise HoeError(f"{where} has no topic {topic}; its Odometry topics: {', '.join(found) or 'none'}")
    conns = [c for c in by_topic[topic] if c.msgtype == ODOMETRY]
    if not conns:
        raise HoeError(f"topic {topic} of {where} carries {by_topic[topic][0].msgtype}, not {ODOMETRY}: give the "
                       "robot's odometry topic (e.g. /odom)")
    stamps, xs, ys, yaws, use_log = [], [], [], [], None
    try:
        for conn, log_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if use_log is None:
                use_log = int(msg.header.stamp.sec) == 0 and int(msg.header.stamp.nanosec) == 0
            pose = odometry_pose(msg)
            if pose is None:
                raise HoeError(f"{where} {topic}: message {len(stamps)} has a pose that is not finite or a zero "
                               "quaternion: the odometry is broken")
            stamps.append(stamp_ns(msg, log_ns, use_log))
            xs.append(pose.x)
            ys.append(pose.y)
            yaws.append(pose.yaw)
    except HoeError:
        raise
    except Exception as e:  # a message the library cannot deserialise
        raise HoeError(f"{where} {topic}: odometry message {len(stamps)} could not be read ({first_line(e)}): the "
                       "bag is damaged") from None
    if not stamps:
        raise HoeError(f"odometry topic {topic} of {where} has no messages")
    return OdometryTrack(stamps, xs, ys, yaws)


def check_overlap(track: OdometryTrack, first_ns: int, last_ns: int, topic: str, where: str) -> None:
    """Refuse odometry that covers none of the colour frames' time span [first_ns, last_ns]."""
    if track.t[-1] + track.tol < first_ns or track.t[0] - track.tol > last_ns:
        raise HoeError(f"the odometry of {where} {topic} ({track.t[0] / 1e9:.3f}-{track.t[-1] / 1e9:.3f} s) does not "
                       f"overlap the images ({first_ns / 1e9:.3f}-{last_ns / 1e9:.3f} s): they were stamped by "
                       "different clocks, or recorded apart")
