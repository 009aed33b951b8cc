"""External boxes (--boxes FILE): parsing, ordering, missing frames and error line numbers."""
from __future__ import annotations

import numpy as np
import pytest

from runtime.detect.boxes import ExternalBoxes
from runtime.errors import HoeError


def _write(tmp_path, text, name="boxes.jsonl"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_parses_frames_scores_and_sorts_by_score(tmp_path):
    p = _write(tmp_path, '{"frame": 0, "boxes": [[10, 20, 30, 60], [1, 2, 3, 4, 0.5]]}\n'
                         "\n"
                         '{"frame": 2, "boxes": [[0, 0, 5, 5, 0.2], [5, 5, 9, 9.5, 0.9]], "time_s": 0.08}\n'
                         '{"frame": 3, "boxes": []}\n')
    eb = ExternalBoxes(p)
    assert eb.frames == [0, 2, 3] and len(eb) == 3
    d0 = eb.for_frame(0)
    np.testing.assert_array_equal(d0.boxes, [[10, 20, 30, 60], [1, 2, 3, 4]])
    np.testing.assert_allclose(d0.scores, [1.0, 0.5])  # score defaults to 1.0
    d2 = eb.for_frame(2)
    np.testing.assert_allclose(d2.boxes, [[5, 5, 9, 9.5], [0, 0, 5, 5]])  # highest score first
    np.testing.assert_allclose(d2.scores, [0.9, 0.2])
    assert len(eb.for_frame(3)) == 0


def test_absent_frame_is_empty(tmp_path):
    eb = ExternalBoxes(_write(tmp_path, '{"frame": 5, "boxes": [[0, 0, 1, 1]]}\n'))
    for i in (0, 4, 6, 10_000):
        d = eb.for_frame(i)
        assert len(d) == 0 and d.boxes.shape == (0, 4)


def test_returned_detections_are_copies(tmp_path):
    eb = ExternalBoxes(_write(tmp_path, '{"frame": 0, "boxes": [[0, 0, 1, 1]]}\n'))
    eb.for_frame(0).boxes[0, 0] = 99
    assert eb.for_frame(0).boxes[0, 0] == 0


@pytest.mark.parametrize("bad_line, what", [
    ('{"frame": 1, "boxes": [[0, 0, 1, 1]]', "not valid JSON"),
    ('[1, 2, 3]', 'expected an object with "frame" and "boxes"'),
    ('{"frame": -1, "boxes": []}', '"frame" must be a non-negative integer'),
    ('{"frame": 1.5, "boxes": []}', '"frame" must be a non-negative integer'),
    ('{"frame": true, "boxes": []}', '"frame" must be a non-negative integer'),
    ('{"frame": 1, "boxes": {"a": 1}}', '"boxes" must be a list'),
    ('{"frame": 1, "boxes": [[0, 0, 1]]}', "box 0 is"),
    ('{"frame": 1, "boxes": [[0, 0, 1, 1], [0, 0, "a", 1]]}', "box 1 is"),
    ('{"frame": 1, "boxes": [[0, 0, NaN, 1]]}', "box 0 is"),
    ('{"frame": 1, "boxes": [[10, 10, 5, 20]]}', "box 0 .* has no area"),
    ('{"frame": 0, "boxes": []}', "frame 0 already given on line 1"),
])
def test_bad_line_names_file_and_line(tmp_path, bad_line, what):
    p = _write(tmp_path, '{"frame": 0, "boxes": [[0, 0, 10, 10]]}\n\n' + bad_line + "\n")
    with pytest.raises(HoeError) as e:
        ExternalBoxes(p)
    msg = str(e.value)
    assert f"{p}:3:" in msg  # the blank line 2 still counts
    assert "\n" not in msg
    import re
    assert re.search(what, msg), msg


def test_missing_and_undecodable_file(tmp_path):
    with pytest.raises(HoeError, match="boxes file not found"):
        ExternalBoxes(tmp_path / "nope.jsonl")
    p = tmp_path / "bin.jsonl"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(HoeError, match="bin.jsonl"):
        ExternalBoxes(p)


def test_line_numbers_count_newlines_only(tmp_path):
    # Windows line ends read as usual; a lone carriage return inside a line does not start a new line (editors,
    # sed and wc -l count only \n), so the error names line 2 of this three-line file, not line 3
    p = tmp_path / "crlf.jsonl"
    p.write_bytes(b'{"frame": 0, "boxes": [[0, 0, 10, 10]]}\r\n{"frame": 1, "boxes": []}\r\n')
    assert ExternalBoxes(p).frames == [0, 1]
    p.write_bytes(b'{"frame": 0, "boxes": []}\n\r[1]\n{"frame": 2, "boxes": []}\n')
    with pytest.raises(HoeError, match=r"crlf\.jsonl:2: expected an object"):
        ExternalBoxes(p)
