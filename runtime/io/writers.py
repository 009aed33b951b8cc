"""The stream's outputs: JSON lines and an annotated video, each a ``runtime.types.ResultWriter``.

Both write as they go and flush what they write, so an interrupted run (Ctrl-C, a broken stream, a crash)
leaves files whose every finished frame is complete: every JSON line is whole, the video (PyAV) holds every
frame that reached the disk, cut back to the last whole frame after a failed write.
``check_output_path`` checks a path before any processing, so a run never fails after its first frame
because of an output that could have been checked up front.
"""
from __future__ import annotations

import json
import os
import sys
import time
from collections import deque
from fractions import Fraction
from pathlib import Path
from typing import IO

import cv2
import numpy as np

from runtime.errors import HoeError
from runtime.io.draw import draw_frame
from runtime.types import Frame, FrameResult


def _check_parent(p: Path, what: str) -> Path:
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise HoeError(f"cannot write {what} {p}: folder {parent} does not exist")
    return parent


def check_new_output_path(path: str | Path, what: str, why: str = "remove it or choose a new path") -> Path:
    """Fail before any processing unless ``path`` can be created new (outputs that are never overwritten: a
    bag folder, an MCAP file)."""
    p = Path(path)
    if p.exists():
        raise HoeError(f"{what} {p} exists already; {why}")
    if not os.access(_check_parent(p, what), os.W_OK):
        raise HoeError(f"cannot write {what} {p}: permission denied in {p.parent}")
    return p


def check_output_path(path: str | Path, what: str, inputs: tuple = ()) -> Path:
    """Fail before any processing if ``path`` cannot be written (missing folder, a directory, no permission,
    or the same file as an input, which writing would destroy)."""
    p = Path(path)
    if p.is_dir():
        raise HoeError(f"{what} {p} is a directory; give a file path")
    parent = _check_parent(p, what)
    if p.exists() and not os.access(p, os.W_OK) or not p.exists() and not os.access(parent, os.W_OK):
        raise HoeError(f"cannot write {what} {p}: permission denied")
    for other in inputs:
        if other is not None and p.exists() and Path(other).exists() and os.path.samefile(p, other):
            raise HoeError(f"{what} {p} is the same file as the input {other}; choose another output path")
    return p


def check_video_output_path(path: str | Path, inputs: tuple = ()) -> Path:
    """``check_output_path`` for ``--output-video``, and a name whose suffix picks one of
    ``AnnotatedVideoWriter.CONTAINERS``."""
    p = check_output_path(path, "video output", inputs)
    if p.suffix.lower() not in AnnotatedVideoWriter.CONTAINERS:
        raise HoeError(f"cannot write video output {p}: name it {', '.join(AnnotatedVideoWriter.CONTAINERS)} "
                       "(the container follows the name)")
    return p


class JsonLinesWriter:
    """One JSON object per frame (``FrameResult.to_json()``), each line flushed as soon as it is written, so an
    interrupted run leaves a file whose every line is complete. ``"-"`` writes to ``stream`` (stdout).

    A failed write (a full disk, a file-size limit, a path that became unwritable) is a HoeError naming the
    file and the reason; the file is first cut back to its last complete line, so every line before the
    failure stays valid JSON. A closed pipe (``| head -n 1``) is a BrokenPipeError, which the command ends on
    quietly."""

    stage = "write"

    def __init__(self, path: str | Path, stream: IO[str] | None = None):
        self.path = str(path)
        self._own = self.path != "-"
        self._good_bytes = 0  # the file's size after the last complete line
        self.failed = False
        if self._own:
            check_output_path(self.path, "JSON output")
            try:
                self._f: IO[str] = open(self.path, "w", encoding="utf-8")
            except OSError as e:
                raise HoeError(f"cannot write JSON output {self.path}: {e.strerror}") from None
        else:
            self._f = stream if stream is not None else sys.stdout
        self.lines = 0

    def write(self, frame: Frame | None, result: FrameResult) -> None:
        # allow_nan=False: NaN is not JSON; a NaN here is a bug upstream and must not produce an invalid file
        line = json.dumps(result.to_json(), allow_nan=False, separators=(",", ":")) + "\n"
        try:
            self._f.write(line)
            self._f.flush()
        except BrokenPipeError:
            self.failed = True
            raise
        except OSError as e:
            self.failed = True
            self._cut_back()
            raise HoeError(f"cannot write JSON output {self.path} at frame {result.frame}: {e.strerror}; "
                           f"the {self.lines} lines before it are complete") from None
        self._good_bytes += len(line.encode("utf-8"))
        self.lines += 1

    def _cut_back(self) -> None:
        """After a failed write: drop whatever part of the failed line reached the file."""
        if not self._own:
            return
        try:
            os.truncate(self.path, self._good_bytes)
        except OSError:
            pass  # the file cannot be changed either: what is there is what the OS kept

    def close(self) -> None:
        if not self._own or self._f.closed:
            return
        try:
            self._f.close()
        except OSError:  # the buffered rest of a failed line: already reported by write
            if not self.failed:
                raise HoeError(f"cannot finish JSON output {self.path}") from None
        if self.failed:
            self._cut_back()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _CheckedFile:
    """The video file as PyAV sees it (it calls ``write``, ``seek``, ``tell``): Python's own unbuffered writes,
    each retried until every byte is down, so a refused write (a full disk, a file-size limit) is an OSError
    here whatever FFmpeg then does with it (PyAV's ``close()`` reports none for the closing index), kept in
    ``error``."""

    def __init__(self, path: Path):
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 (closed by close())
        self.error: OSError | None = None
        self.end = 0  # the end of the furthest byte written

    def write(self, data) -> int:
        view = memoryview(data)
        try:
            while view:
                view = view[self._f.write(view):]
        except OSError as e:
            self.error = self.error or e
            raise
        self.end = max(self.end, self._f.tell())
        return len(data)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._f.seek(offset, whence)

    def tell(self) -> int:
        return self._f.tell()

    def cut(self, size: int) -> None:
        try:
            self._f.truncate(size)
        except OSError:
            pass  # the file cannot be changed either: what is there is what the OS kept

    def close(self) -> None:
        self._f.close()


class AnnotatedVideoWriter:
    """The annotated frames (runtime/io/draw.py) as an MPEG-4 Part 2 video (mp4v), with the writer's own frame
    rate over the last second in the header; the container is the one the name asks for (``CONTAINERS``).
    Frames of another size are resized to the first one.

    PyAV (FFmpeg's libavformat and libavcodec) encodes and muxes into ``_CheckedFile``. Every frame reaches the
    disk as it is written:
    an MP4, M4V or MOV file is *fragmented* (``movflags=frag_every_frame+empty_moov``: ``ftyp``, a ``moov``
    without samples, then a ``moof`` + ``mdat`` per frame, an ``mfra`` index at the end), a Matroska file starts
    a cluster per frame (``cluster_time_limit=0``), and ``flush_packets=1`` hands each packet's bytes to the OS
    before ``mux`` returns, so a run cut short (a full disk, SIGKILL) leaves a file holding every frame on disk.
    After a failed write (seen in ``_CheckedFile``) the writer cuts the file back to its size after the last
    good ``mux`` (``_good_bytes``), a whole number of frames, and raises a HoeError naming the file, the cause
    and the frames kept. Which endings each container survives: docs/runtime.md."""

    CODEC = "mpeg4"  # MPEG-4 Part 2 (FourCC mp4v), what OpenCV's writer wrote; every container below takes it
    # name suffix -> FFmpeg muxer, and the muxer options that put every frame on disk as it is written
    _FRAGMENTED = {"movflags": "frag_every_frame+empty_moov"}
    CONTAINERS = {".mp4": ("mp4", _FRAGMENTED), ".m4v": ("ipod", _FRAGMENTED), ".mov": ("mov", _FRAGMENTED),
                  ".mkv": ("matroska", {"cluster_time_limit": "0"}), ".avi": ("avi", {})}
    # AVI writes a frame's chunk when the frame is muxed; the others write it with the next frame (a fragment's or
    # a cluster's duration needs the next time stamp): their file holds one frame less than was muxed
    _HOLDS_LAST = {"avi"}
    GOP = 12  # frames from one key frame to the next (OpenCV's choice)
    stage = "draw"  # drawing and encoding

    def __init__(self, path: str | Path, fps: float, size_wh: tuple[int, int], untrained: bool = False):
        self.path = check_video_output_path(path)
        try:
            import av  # here, not at the top: only a run that writes a video loads FFmpeg's libraries (70 ms)
        except ImportError:
            raise HoeError(f"cannot write video output {self.path}: PyAV is not installed (pip install av, or "
                           "reinstall this package: it is a dependency)") from None
        self.size = (int(size_wh[0]), int(size_wh[1]))
        self.untrained = untrained
        if self.size[0] <= 0 or self.size[1] <= 0:
            raise HoeError(f"cannot write video output {self.path}: the source reports no frame size")
        self._muxer, options = self.CONTAINERS[self.path.suffix.lower()]
        rate = Fraction(float(fps) if fps and fps > 0 else 10.0).limit_denominator(1001)
        self._errors = (OSError, av.FFmpegError)  # a refused write comes back as either, after FFmpeg's trailer
        try:
            self._file = _CheckedFile(self.path)
        except OSError as e:
            raise HoeError(f"cannot write video output {self.path}: {e.strerror}") from None
        try:
            # buffer_size: a frame's bytes leave in one write (a kill lands between frames, not inside one)
            self._out = av.open(self._file, "w", format=self._muxer, options={**options, "flush_packets": "1"},
                                buffer_size=1 << 20)
            s = self._stream = self._out.add_stream(self.CODEC, rate=rate)
            s.width, s.height, s.pix_fmt = (*self.size, "yuv420p")
            # OpenCV's writer's settings (videoio's FFmpeg backend): a bit rate of 1.5 bits per pixel and frame
            # as a ceiling and a quantiser of at least 3, which on these frames sets the quality and the size
            s.codec_context.gop_size = self.GOP
            s.codec_context.bit_rate = int(min(1.5 * float(rate) * self.size[0] * self.size[1], 2**31 - 1))
            s.codec_context.qmin = 3
            # one encoder thread: the same bytes on every machine (slices follow the thread count), and the
            # cores stay with the engines (the encoder takes about 1 ms a frame at 768 x 576)
            s.codec_context.thread_count = 1
        except self._errors as e:
            self._file.close()
            raise HoeError(f"cannot write video output {self.path}: FFmpeg refused the {self._muxer} muxer or "
                           f"the {self.CODEC} encoder ({e})") from None
        self._av_frame = av.VideoFrame
        self.frames = 0  # frames given to the encoder
        self.frames_kept = 0  # frames whose bytes are in the file
        self._packets = 0
        self._good_bytes = 0  # the file's end after the last mux that wrote: the point a failed write cuts back to
        self.failed = False
        self._closed = False
        self._times: deque = deque()

    def _fps(self) -> float | None:
        now = time.perf_counter()
        self._times.append(now)
        while len(self._times) > 2 and now - self._times[0] > 1.0:
            self._times.popleft()
        span = self._times[-1] - self._times[0]
        return (len(self._times) - 1) / span if len(self._times) > 1 and span > 0 else None

    def write(self, frame: Frame, result: FrameResult) -> None:
        self.write_image(draw_frame(frame.image, result, fps=self._fps(), untrained=self.untrained), result.frame)

    def write_image(self, image_bgr: np.ndarray, index: int | None = None) -> None:
        if self.failed:
            return
        if (image_bgr.shape[1], image_bgr.shape[0]) != self.size:
            image_bgr = cv2.resize(image_bgr, self.size, interpolation=cv2.INTER_AREA)
        # BGR -> YUV 4:2:0 by OpenCV (BT.601; 0.2 ms at 480 x 360, swscale's in PyAV 1.0 ms), which needs even
        # sides; an odd-sized frame goes through swscale
        if self.size[0] % 2 == 0 and self.size[1] % 2 == 0:
            picture = self._av_frame.from_ndarray(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2YUV_I420), format="yuv420p")
        else:
            picture = self._av_frame.from_ndarray(np.ascontiguousarray(image_bgr), format="bgr24")
        picture.pts = self.frames
        try:
            self._mux(self._stream.encode(picture))
        except self._errors as e:
            self._fail(self._file.error or e, f"at frame {self.frames if index is None else index}")
        self.frames += 1

    def _mux(self, packets) -> None:
        for packet in packets:
            self._out.mux(packet)
            if self._file.error is not None:
                raise self._file.error
            self._packets += 1
            size = self._file.end
            if size != self._good_bytes:  # the muxer wrote: every frame before this packet (AVI: and it) is on disk
                self._good_bytes = size
                self.frames_kept = self._packets - (self._muxer not in self._HOLDS_LAST)

    def _fail(self, e: Exception, where: str) -> None:
        """After a failed write: close the file, cut it back to the last good write, raise one line."""
        self.failed = self._closed = True
        try:
            self._out.close()
        except self._errors:
            pass  # FFmpeg writes nothing more once a write failed; what is there is cut back below
        self._file.cut(self._good_bytes)
        self._file.close()
        verb = "write" if where else "finish"
        cause = getattr(e, "strerror", None) or e
        raise HoeError(f"cannot {verb} video output {self.path}{where and ' ' + where}: {cause}; "
                       f"the video holds the {self.frames_kept} frames that reached the disk") from None

    def close(self) -> None:
        """Finish the video (the last frame and the container's index); safe to call twice."""
        if self._closed:
            return
        try:
            self._mux(self._stream.encode(None))  # the encoder's last packets (none for mpeg4: no B-frames)
            self._out.close()
            if self._file.error is not None:
                raise self._file.error
            self._file.close()
        except self._errors as e:
            self._fail(self._file.error or e, "")
        self._closed = True
        self.frames_kept = self._packets

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
