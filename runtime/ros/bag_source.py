"""Frames from a ROS bag's image topic (``hoe-infer --bag PATH [--topic NAME]``), and its camera calibration.

Reads ROS 1 ``.bag`` files, ROS 2 bag folders (sqlite3 or MCAP storage) and bare ``.mcap`` files through
``rosbags.highlevel.AnyReader`` (the optional ``[ros]`` packages, imported only when a bag is opened).
What the code relies on, in words: docs/robot_inputs.md.

Per message of the chosen topic, in the bag's log-time order, one ``runtime.types.Frame``:
- ``image``: BGR uint8. ``sensor_msgs/msg/Image``: its size, ``step`` (rows may be padded) and data length
  are checked here, padded rows are packed, then ``rosbags.image.image_to_cvimage`` converts it (its table
  maps the ROS Bayer and YUV names to OpenCV's conversions; 16-bit encodings are scaled to 8 bits).
  ``sensor_msgs/msg/CompressedImage``: its PNG/JPEG header's size is checked, then ``cv2.imdecode``;
- ``index``: the message's position in the topic; ``stamp_ns``: ``header.stamp`` in nanoseconds;
  ``frame_id``: ``header.frame_id``; ``time_s`` = (stamp - first stamp) / 1e9. A bag whose first header
  stamp is zero (a driver that never filled it) is timed by the log times instead (stamp_ns stays the
  header's, so outputs still copy the source header).

``SourceInfo``: kind "bag", name "PATH TOPIC", fps = 1e9 / the median of the positive intervals between the
first ``FPS_PROBE`` stamps (robust to a dropped frame or a burst; ``fps=`` overrides it), the first image's
size, frame_count = the topic's message count. ``camera_info``: the first ``sensor_msgs/msg/CameraInfo`` of
``camera_info_topic`` as a ``runtime.robot.camera.CameraIntrinsics`` (None without that topic), as
``info.camera_info`` and ``camera_info``.

Depth (``depth_topic``, docs/depth.md): a ``sensor_msgs/msg/Image`` topic of depth aligned to the colour
image, ``16UC1`` (millimetres) or ``32FC1`` (metres); 0, NaN and infinities are no reading (NaN in
``DepthImage.metres``, float32 metres, ``depth_image_to_metres``). Its calibration from
``depth_camera_info_topic``, else None (the colour camera's, scaled). Each colour frame gets the depth frame
nearest in stamp within half a colour frame period (``runtime.robot.depth.StampMatcher``; a stream whose first
header stamp is zero is timed by its log times), read on a second reader of the same bag; a frame without
one has ``depth`` None. Refused while opening: another encoding, a depth image that is not a scaled copy of
the colour image without a depth calibration, and a bag in which no colour frame has a depth frame within
the tolerance (the stamps are scanned as far as the first match, the whole bag when there is none).

Odometry (``odom_topic``, for the walking cue): a ``nav_msgs/msg/Odometry`` topic read whole while opening,
each frame's ``odom`` the robot's planar pose at the frame's stamp (runtime/ros/bag_odometry.py), None where
the odometry has a gap.

Bad input: everything found while opening (a path that is no bag, a missing or non-image topic, an
encoding that is not a camera image, a size that does not add up, an absurd size, a CameraInfo without
focal length) is one ``HoeError`` line before any output is created. While opening, the first
``FPS_PROBE`` messages are deserialised and the first is decoded, so a topic whose images cannot be read,
or a damaged message among those, is refused there; a bad message later ends the stream with
``StreamBrokenError`` (exit code 3) after every earlier frame was processed and written.
"""
from __future__ import annotations

import math
import statistics
import struct
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

from runtime.errors import HoeError, first_line
from runtime.io import DEFAULT_IMAGE_FPS, ClosingSource, PrefetchSource, SourceInfo, StreamBrokenError
from runtime.robot import CameraIntrinsics, DepthImage, StampMatcher, any_match, check_scalable
from runtime.ros.bag_odometry import check_overlap, read_odometry
from runtime.types import Frame

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMAGE_TYPES = (IMAGE, COMPRESSED)
FPS_PROBE = 50  # stamps read while opening to estimate the frame rate
MAX_IMAGE_SIDE = 1 << 15  # pixels; a message claiming more is refused before anything is allocated
MAX_IMAGE_PIXELS = 1 << 27  # ~134 megapixels
DEPTH_ENCODINGS = ("16UC1", "32FC1")  # what ROS depth cameras publish (millimetres, metres)
ALIASES = {"8UC1": "mono8", "8UC3": "bgr8", "8UC4": "bgra8"}
# 8- and 16-bit camera encodings, (channels, bytes per channel); 16-bit ones are scaled to 8 bits
ENCODINGS = {
    "mono8": (1, 1), "bgr8": (3, 1), "rgb8": (3, 1), "bgra8": (4, 1), "rgba8": (4, 1),
    "bayer_rggb8": (1, 1), "bayer_bggr8": (1, 1), "bayer_gbrg8": (1, 1), "bayer_grbg8": (1, 1),
    "uyvy": (2, 1), "yuv422": (2, 1), "yuyv": (2, 1), "yuv422_yuy2": (2, 1),
    "mono16": (1, 2), "bgr16": (3, 2), "rgb16": (3, 2), "bgra16": (4, 2), "rgba16": (4, 2),
    "bayer_rggb16": (1, 2), "bayer_bggr16": (1, 2), "bayer_gbrg16": (1, 2), "bayer_grbg16": (1, 2),
}


class ImageMessageError(HoeError):
    """An image message that cannot be turned into a frame (the message says why)."""


def _rosbags():
    """(AnyReader, a ROS 2 typestore for bags that carry no type definitions, image_to_cvimage), or one line."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.image import image_to_cvimage
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise HoeError("reading ROS bags needs the optional ROS packages: pip install .[ros]") from None
    return AnyReader, get_typestore(Stores.ROS2_HUMBLE), image_to_cvimage


def _check_size(width: int, height: int, where: str) -> None:
    if width <= 0 or height <= 0:
        raise ImageMessageError(f"{where}: the image is empty ({width} x {height} pixels)")
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE or width * height > MAX_IMAGE_PIXELS:
        raise ImageMessageError(f"{where}: the message claims an absurd image size ({width} x {height} pixels; "
                                f"at most {MAX_IMAGE_SIDE} a side and {MAX_IMAGE_PIXELS} pixels are read): "
                                "the message is corrupt")


def raw_image_to_bgr(msg, where: str, image_to_cvimage) -> np.ndarray:
    """sensor_msgs/msg/Image -> BGR uint8 (H, W, 3), a new array; ImageMessageError when it cannot be one."""
    encoding = ALIASES.get(msg.encoding, msg.encoding)
    if encoding in DEPTH_ENCODINGS:
        raise ImageMessageError(f"{where}: encoding {msg.encoding} is a depth image, not a camera image; give the "
                                "colour (or grey) image topic with --topic")
    if encoding not in ENCODINGS:
        raise ImageMessageError(f"{where}: image encoding {msg.encoding!r} is not supported; supported: "
                                f"{', '.join(ENCODINGS)} (and CompressedImage)")
    width, height, step = int(msg.width), int(msg.height), int(msg.step)
    _check_size(width, height, where)
    channels, nbytes = ENCODINGS[encoding]
    row = width * channels * nbytes
    data = msg.data
    if step < row:
        raise ImageMessageError(f"{where}: step {step} is shorter than a row of {width} pixels x {channels * nbytes} "
                                f"bytes ({msg.encoding}) = {row} bytes: the message is corrupt")
    if len(data) != step * height:
        raise ImageMessageError(f"{where}: the data has {len(data)} bytes, but height x step = {height} x {step} = "
                                f"{step * height} ({msg.encoding}, {width} pixels x {channels * nbytes} bytes a row): "
                                "the message is corrupt")
    packed = np.asarray(data, dtype=np.uint8)
    if step != row:  # rows padded to ``step`` bytes: keep the first ``row`` bytes of each
        packed = np.ascontiguousarray(packed.reshape(height, step)[:, :row]).reshape(-1)
    like = SimpleNamespace(encoding=encoding, width=width, height=height, is_bigendian=msg.is_bigendian, data=packed)
    out = image_to_cvimage(like, "bgr8")
    if np.may_share_memory(out, data):
        out = out.copy()  # never hand out a view of the bag's read-only buffer
    return out


def depth_image_to_metres(msg, where: str) -> np.ndarray:
    """sensor_msgs/msg/Image 16UC1 (mm) or 32FC1 (m) -> (H, W) float32 metres, NaN = no reading; a new array."""
    if msg.encoding not in DEPTH_ENCODINGS:
        raise ImageMessageError(f"{where}: depth encoding {msg.encoding!r} is not read; depth must be 16UC1 "
                                "(millimetres) or 32FC1 (metres), as ROS depth cameras publish it")
    width, height, step = int(msg.width), int(msg.height), int(msg.step)
    _check_size(width, height, where)
    nbytes = 2 if msg.encoding == "16UC1" else 4
    row = width * nbytes
    if step < row or len(msg.data) != step * height:
        raise ImageMessageError(f"{where}: {msg.encoding} {width} x {height} needs rows of {row} bytes, but step is "
                                f"{step} and the data has {len(msg.data)} bytes (height x step = {step * height}): "
                                "the message is corrupt")
    rows = np.asarray(msg.data, np.uint8).reshape(height, step)[:, :row]
    order = ">" if msg.is_bigendian else "<"
    raw = np.ascontiguousarray(rows).view(f"{order}u2" if nbytes == 2 else f"{order}f4").reshape(height, width)
    metres = raw.astype(np.float32) * np.float32(0.001 if nbytes == 2 else 1.0)
    metres[~(np.isfinite(metres) & (metres > 0))] = np.nan
    return metres


def _compressed_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header, without decoding; None for another or an unreadable header."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and len(data) >= 24:
        return struct.unpack(">II", data[16:24])
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= len(data):  # JPEG segments: FF marker, 2-byte big-endian length (which counts itself)
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:  # markers without a length
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # start of frame: P, height, width
            if i + 9 > len(data):
                return None
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return width, height
        if marker == 0xDA:  # start of scan before any frame header
            return None
        i += 2 + length
    return None


def compressed_image_to_bgr(msg, where: str) -> np.ndarray:
    """sensor_msgs/msg/CompressedImage -> BGR uint8 (H, W, 3); ImageMessageError when it cannot be one."""
    fmt = str(msg.format).strip()
    if "compresseddepth" in fmt.lower().replace(" ", "") or fmt.split(";")[0].strip() in DEPTH_ENCODINGS:
        raise ImageMessageError(f"{where}: format {fmt!r} is a compressed depth image, not a camera image; give the "
                                "colour (or grey) image topic with --topic")
    data = np.asarray(msg.data, dtype=np.uint8)
    size = _compressed_size(data[: 1 << 18].tobytes())  # the frame header follows the (<= 64 kB) EXIF segments
    if size is not None:
        _check_size(*size, where)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION) if len(data) else None
    if image is None:
        raise ImageMessageError(f"{where}: the {len(data)} bytes of format {fmt!r} could not be decoded as an "
                                "image (corrupt, or a format OpenCV does not read)")
    return image


def _stamp_ns(msg) -> int:
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _topics_line(conns_by_topic: dict, types=IMAGE_TYPES) -> str:
    names = [f"{t} ({cs[0].msgtype.rsplit('/', 1)[-1]}, {sum(c.msgcount for c in cs)} messages)"
             for t, cs in sorted(conns_by_topic.items()) if cs[0].msgtype in types]
    return ", ".join(names) if names else "none"


class BagSource:
    """The frames of one image topic of a ROS bag (see the module docstring)."""

    def __init__(self, path: str | Path, topic: str | None = None, camera_info_topic: str | None = None,
                 fps: float | None = None, depth_topic: str | None = None,
                 depth_camera_info_topic: str | None = None, odom_topic: str | None = None):
        self.path = Path(path)
        AnyReader, typestore, self._convert = _rosbags()
        if not self.path.exists():
            raise HoeError(f"bag not found: {self.path}")
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            raise HoeError(f"{self.path} is a folder but not a ROS 2 bag (it has no metadata.yaml); give a ROS 2 "
                           "bag folder, a ROS 1 .bag file or an .mcap file")
        if self.path.is_file() and self.path.suffix.lower() not in (".bag", ".mcap", ".db3"):
            raise HoeError(f"{self.path} is not a bag (expected a ROS 1 .bag file, an .mcap file or a ROS 2 bag "
                           "folder); a video goes with --video")
        self._reader = None
        self.dropped_frames = None  # a bag is read in order: nothing is dropped
        self.camera_info: CameraIntrinsics | None = None
        self.depth_topic, self.depth_camera_info, self._depth_reader = depth_topic, None, None
        self.depth_matched = 0  # colour frames handed out with a matched depth image
        self.odometry = None  # the odom topic's poses (runtime/ros/bag_odometry.py), with odom_topic
        self.odom_matched = 0  # colour frames handed out with an odometry pose
        self._open_reader = lambda: AnyReader([self.path], default_typestore=typestore)
        try:
            reader = self._open_reader()
            reader.open()
        except Exception as e:  # the library's many ways of saying "not a bag I can read"
            raise HoeError(f"{self.path} could not be read as a ROS bag ({first_line(e)}): it is not a bag, or it "
                           "is damaged or cut short (an unfinished recording lacks its index)") from None
        self._reader = reader
        try:
            self._open(topic, camera_info_topic, fps)
            if depth_camera_info_topic is not None and depth_topic is None:
                raise HoeError("--depth-camera-info-topic needs --depth-topic")
            if depth_topic is not None:
                self._open_depth(depth_topic, depth_camera_info_topic)
            if odom_topic is not None:
                self._open_odometry(odom_topic)
        except BaseException:
            self.close()
            raise

    def _open(self, topic: str | None, camera_info_topic: str | None, fps: float | None) -> None:
        by_topic: dict[str, list] = {}
        for c in self._reader.connections:
            by_topic.setdefault(c.topic, []).append(c)
        images = _topics_line(by_topic)
        if topic is None:
            found = [t for t, cs in by_topic.items() if cs[0].msgtype in IMAGE_TYPES]
            if not found:
                raise HoeError(f"{self.path} has no image topic (sensor_msgs Image or CompressedImage); its topics: "
                               f"{_topics_line(by_topic, {c.msgtype for c in self._reader.connections})}")
            if len(found) > 1:
                raise HoeError(f"{self.path} has {len(found)} image topics; choose one with --topic: {images}")
            topic = found[0]
        if topic not in by_topic:
            raise HoeError(f"{self.path} has no topic {topic}; its image topics: {images}")
        conns = [c for c in by_topic[topic] if c.msgtype in IMAGE_TYPES]
        if not conns:
            raise HoeError(f"topic {topic} of {self.path} carries {by_topic[topic][0].msgtype}, not images; its image "
                           f"topics: {images}")
        if len({c.msgtype for c in conns}) > 1:
            raise HoeError(f"topic {topic} of {self.path} mixes Image and CompressedImage connections")
        self.topic, self.msgtype, self._conns = topic, conns[0].msgtype, conns
        count = sum(c.msgcount for c in conns)
        if count == 0:
            raise HoeError(f"topic {topic} of {self.path} has no messages")
        if camera_info_topic is not None:
            self.camera_info = self._read_camera_info(by_topic, camera_info_topic)
        stamps, self._first = [], None
        try:
            for conn, log_ns, raw in self._reader.messages(connections=conns):
                msg = self._reader.deserialize(raw, conn.msgtype)
                if not stamps:
                    self._first = (msg, self._decode(msg, 0))
                    self._use_log_time = _stamp_ns(msg) == 0
                stamps.append(log_ns if self._use_log_time else _stamp_ns(msg))
                if len(stamps) >= FPS_PROBE:
                    break
        except HoeError:
            raise
        except Exception as e:  # a message the library cannot deserialise
            raise HoeError(f"{self.path} {topic}: message {len(stamps)} could not be read ({first_line(e)}): the "
                           "bag is damaged") from None
        if not stamps:
            raise HoeError(f"topic {topic} of {self.path} has no readable messages")
        self._t0 = stamps[0]
        intervals = [b - a for a, b in zip(stamps, stamps[1:]) if b > a]
        est = 1e9 / statistics.median(intervals) if intervals else DEFAULT_IMAGE_FPS
        if fps is None:
            fps = est if math.isfinite(est) and 0 < est <= 1000 else DEFAULT_IMAGE_FPS
        h, w = self._first[1].shape[:2]
        self.info = SourceInfo("bag", f"{self.path} {topic}", float(fps), w, h, count, self.camera_info)

    def _open_odometry(self, topic: str) -> None:
        """The odometry topic, read whole on a reader of its own (runtime/ros/bag_odometry.py)."""
        by_topic: dict[str, list] = {}
        for c in self._reader.connections:
            by_topic.setdefault(c.topic, []).append(c)
        reader = self._open_reader()
        reader.open()
        try:
            self.odometry = read_odometry(reader, by_topic, topic, str(self.path), self._key)
        finally:
            reader.close()
        span = int(1e9 * self.info.frame_count / self.info.fps)
        check_overlap(self.odometry, self._t0, self._t0 + span, topic, str(self.path))
        self.odom_topic = topic

    def _open_depth(self, topic: str, info_topic: str | None) -> None:
        """The depth topic's checks while opening (module docstring, Depth)."""
        by_topic: dict[str, list] = {}
        for c in self._reader.connections:
            by_topic.setdefault(c.topic, []).append(c)
        if topic not in by_topic:
            raise HoeError(f"{self.path} has no depth topic {topic}; its image topics: {_topics_line(by_topic)}")
        if topic == self.topic:
            raise HoeError(f"--depth-topic {topic} is the colour topic; give the aligned depth image topic")
        types = {c.msgtype for c in by_topic[topic]}
        if types != {IMAGE}:
            raise HoeError(f"depth topic {topic} of {self.path} carries {', '.join(sorted(types))}; depth is read "
                           f"from {IMAGE} (16UC1 or 32FC1), not compressed: record the raw depth topic "
                           "(e.g. /camera/aligned_depth_to_color/image_raw)")
        if info_topic is not None:
            self.depth_camera_info = self._read_camera_info(by_topic, info_topic)
        self._depth_conns = by_topic[topic]
        self._depth_reader = self._open_reader()
        self._depth_reader.open()
        first = next(self._depth_messages(), None)
        if first is None:
            raise HoeError(f"depth topic {topic} of {self.path} has no messages")
        image = depth_image_to_metres(first[1][1], f"{self.path} {topic} message 0")
        if self.depth_camera_info is None:
            check_scalable(image.shape[::-1], (self.info.width, self.info.height))
        self._depth_tol_ns = int(0.5e9 / self.info.fps)
        colour = (self._key(msg, log_ns, self._use_log_time) for _, log_ns, msg in self._colour_messages())
        if not any_match(colour, (s for s, _ in self._depth_messages()), self._depth_tol_ns):
            raise HoeError(f"no depth frame of {topic} lies within {self._depth_tol_ns / 1e6:.1f} ms (half a frame "
                           f"period) of a colour frame of {self.topic} anywhere in {self.path}: the two topics' "
                           "header stamps do not overlap (a different clock, or a different recording?)")

    @staticmethod
    def _key(msg, log_ns: int, use_log_time: bool) -> int:
        return log_ns if use_log_time else _stamp_ns(msg)

    def _colour_messages(self):
        for conn, log_ns, raw in self._reader.messages(connections=self._conns):
            yield conn, log_ns, self._reader.deserialize(raw, conn.msgtype)

    def _depth_messages(self):
        """(stamp key, (index, message)) of the depth topic in log order; a damaged one is ImageMessageError."""
        index, use_log = 0, None
        try:
            for conn, log_ns, raw in self._depth_reader.messages(connections=self._depth_conns):
                msg = self._depth_reader.deserialize(raw, conn.msgtype)
                if use_log is None:
                    use_log = _stamp_ns(msg) == 0
                yield self._key(msg, log_ns, use_log), (index, msg)
                index += 1
        except Exception as e:
            raise ImageMessageError(f"{self.path} {self.depth_topic}: reading depth message {index} failed "
                                    f"({first_line(e)})") from None

    def _depth_for(self, matcher: StampMatcher | None, key: int) -> DepthImage | None:
        found = None if matcher is None else matcher.match(key)
        if found is None:
            return None
        index, msg = found
        self.depth_matched += 1
        metres = depth_image_to_metres(msg, f"{self.path} {self.depth_topic} message {index}")
        return DepthImage(metres, self.depth_camera_info, _stamp_ns(msg))

    def _read_camera_info(self, by_topic: dict, name: str) -> CameraIntrinsics:
        if name not in by_topic:
            raise HoeError(f"{self.path} has no topic {name}; its CameraInfo topics: "
                           f"{_topics_line(by_topic, (CAMERA_INFO,))}")
        conns = [c for c in by_topic[name] if c.msgtype == CAMERA_INFO]
        if not conns:
            raise HoeError(f"topic {name} of {self.path} carries {by_topic[name][0].msgtype}, not {CAMERA_INFO}")
        where = f"{self.path} {name}"
        try:
            msg = next((self._reader.deserialize(raw, conn.msgtype)
                        for conn, _, raw in self._reader.messages(connections=conns)), None)
        except Exception as e:
            raise HoeError(f"{where}: the first CameraInfo could not be read ({first_line(e)})") from None
        if msg is None:
            raise HoeError(f"{where} has no messages")
        # ROS 2 names the matrices k, d; ROS 1 (as rosbags reads a ROS 1 bag) K, D
        k = msg.k if hasattr(msg, "k") else msg.K
        d = msg.d if hasattr(msg, "d") else msg.D
        if int(msg.width) <= 0 or int(msg.height) <= 0:
            raise HoeError(f"{where}: the CameraInfo has no image size ({msg.width} x {msg.height}): the camera "
                           "is not calibrated; calibrate it or give --camera-info FILE")
        try:
            return CameraIntrinsics.from_camera_info(k, d, int(msg.width), int(msg.height),
                                                     str(msg.distortion_model), where=where)
        except HoeError as e:
            raise HoeError(str(e) if str(e).startswith(where) else f"{where}: {e}") from None

    def _decode(self, msg, index: int) -> np.ndarray:
        where = f"{self.path} {self.topic} message {index}"
        if self.msgtype == COMPRESSED:
            return compressed_image_to_bgr(msg, where)
        return raw_image_to_bgr(msg, where, self._convert)

    def __iter__(self) -> Iterator[Frame]:
        if self._reader is None:
            raise HoeError(f"{self.path}: the bag is closed")
        index = 0
        matcher = None if self._depth_reader is None else StampMatcher(self._depth_messages(), self._depth_tol_ns)
        try:
            for conn, log_ns, raw in self._reader.messages(connections=self._conns):
                if index == 0 and self._first is not None:
                    msg, image = self._first
                    self._first = None  # the decoded first image is handed out once
                else:
                    msg = self._reader.deserialize(raw, conn.msgtype)
                    image = self._decode(msg, index)
                stamp = _stamp_ns(msg)
                t = (log_ns if self._use_log_time else stamp) - self._t0
                key = self._key(msg, log_ns, self._use_log_time)
                depth = self._depth_for(matcher, key)
                odom = None if self.odometry is None else self.odometry.pose_at(key)
                self.odom_matched += odom is not None
                yield Frame(image=image, index=index, time_s=t / 1e9, stamp_ns=stamp, frame_id=str(msg.header.frame_id),
                            depth=depth, odom=odom)
                index += 1
        except ImageMessageError as e:
            raise StreamBrokenError(f"{e}; frames 0-{index - 1} were processed", index) from None
        except HoeError:
            raise
        except Exception as e:  # a damaged chunk or message in the middle of the bag
            done = f"frames 0-{index - 1} were processed" if index else "no frame was processed"
            raise StreamBrokenError(f"{self.path} {self.topic}: reading message {index} failed ({first_line(e)}); "
                                    f"{done}", index) from None

    def close(self) -> None:
        for name in ("_reader", "_depth_reader"):
            reader = getattr(self, name, None)
            setattr(self, name, None)
            if reader is not None:
                reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_bag(path: str | Path, topic: str | None = None, camera_info_topic: str | None = None,
             fps: float | None = None, prefetch: bool = False, prefetch_depth: int = 4,
             depth_topic: str | None = None, depth_camera_info_topic: str | None = None,
             odom_topic: str | None = None):
    """A ``BagSource`` ready for ``with``, on a reader thread that decodes ahead when ``prefetch``.

    The result has ``.info``, ``.camera_info``, ``.dropped_frames`` (None: a bag drops nothing) and
    ``.close()``, like ``runtime.io.sources.open_source``'s. With ``depth_topic`` its frames carry ``depth``, with
    ``odom_topic`` ``odom`` (runtime/ros/bag_odometry.py)."""
    src = BagSource(path, topic, camera_info_topic, fps, depth_topic, depth_camera_info_topic, odom_topic)
    return ClosingSource(PrefetchSource(src, prefetch_depth) if prefetch else src)
