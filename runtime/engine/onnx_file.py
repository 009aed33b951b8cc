"""An ONNX file read without loading it: its top-level protobuf fields, walked where they lie on disk.

An ONNX file is one ``ModelProto`` message (onnx/onnx.proto): fields as (tag varint, value), a tag being
field number << 3 | wire type (0 varint, 1 fixed 8 bytes, 2 length-delimited, 5 fixed 4 bytes). The graph
(field 7) is skipped by its length, so reading the metadata (field 14) of a file of tens of MB costs a few
page reads.
"""
from __future__ import annotations

import mmap
from pathlib import Path

from runtime.errors import HoeError


def _varint(buf, pos: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = buf[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise ValueError("bad varint")


def _fields(buf, start: int, end: int):
    """(field number, wire type, value or (offset, length)) of a protobuf message in buf[start:end]."""
    pos = start
    while pos < end:
        tag, pos = _varint(buf, pos)
        num, wire = tag >> 3, tag & 7
        if wire == 0:
            value, pos = _varint(buf, pos)
            yield num, wire, value
        elif wire == 2:
            n, pos = _varint(buf, pos)
            if pos + n > end:
                raise ValueError("truncated field")
            yield num, wire, (pos, n)
            pos += n
        elif wire in (1, 5):
            pos += 8 if wire == 1 else 4
        else:
            raise ValueError(f"unsupported wire type {wire}")


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``metadata_props`` of an ONNX file (ModelProto field 14: StringStringEntryProto key=1, value=2),
    read by walking the file's top-level protobuf fields: the graph (tens of MB) is skipped, not parsed. {} for
    a file that is not a readable ONNX model."""
    try:
        with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            props = {}
            for num, wire, val in _fields(buf, 0, len(buf)):
                if num != 14 or wire != 2:
                    continue
                entry = {}
                for k, w, (off, n) in ((k, w, v) for k, w, v in _fields(buf, val[0], val[0] + val[1]) if w == 2):
                    entry[k] = bytes(buf[off:off + n]).decode("utf-8", "replace")
                if 1 in entry:
                    props[entry[1]] = entry.get(2, "")
            return props
    except (OSError, ValueError, IndexError):
        return {}


def onnx_problem(path: str | Path) -> str | None:
    """None when ``path`` holds an ONNX model (a ModelProto with an ``ir_version``, field 1, and a ``graph``,
    field 7, and nothing a protobuf parser would refuse at the top level), else what it is instead, in a few
    words. Reads the top level only: no engine sees the file, so nothing an engine prints reaches the user."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
            if not head:
                return "an empty file"
            if head.lstrip()[:1] in (b"<", b"{", b"#") or head[:2] == b"PK":
                kind = {b"<": "XML or HTML", b"{": "JSON", b"#": "text"}.get(head.lstrip()[:1], "a zip archive")
                return f"{kind}, not an ONNX protobuf"
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
                seen = {(num, wire) for num, wire, _ in _fields(buf, 0, len(buf))}
    except OSError as e:
        return f"unreadable ({e.strerror or e})"
    except (ValueError, IndexError):
        return "not an ONNX protobuf"
    if (1, 0) not in seen or (7, 2) not in seen:
        return "a protobuf without an ONNX model's ir_version and graph"
    return None


def check_onnx_file(path: str | Path, what: str = "model") -> None:
    """Raise a one-line HoeError when ``path`` is not an ONNX model file (``onnx_problem``)."""
    problem = onnx_problem(path)
    if problem:
        raise HoeError(f"{path} is not an ONNX {what} ({problem}); give the .onnx file itself")
