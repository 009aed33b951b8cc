"""runtime.stream.run_stream: how a run ends (source end, max frames, broken stream, stop request) and what
the writers have seen by then, counted by hand."""
from __future__ import annotations

import json

import numpy as np
import pytest

from runtime.detect.boxes import ExternalBoxes
from runtime.errors import EXIT_BROKEN, EXIT_INTERRUPTED, EXIT_OK
from runtime.io.sources import StreamBrokenError
from runtime.pipeline import Pipeline, PipelineConfig
from runtime.stream import StopFlag, run_stream
from runtime.types import Frame, ResultWriter


class ListWriter:
    stage = "write"

    def __init__(self):
        self.frames, self.closed = [], False

    def write(self, frame, result):
        assert frame.index == result.frame
        self.frames.append(result.frame)

    def close(self):
        self.closed = True


def frames(n, broken_at=None):
    for i in range(n):
        if i == broken_at:
            raise StreamBrokenError(f"broke at {i}", i)
        yield Frame(image=np.full((120, 160, 3), 40, np.uint8), index=i, time_s=i / 10)


@pytest.fixture
def pipe(hoe_model_tiny, tmp_path):
    path = tmp_path / "b.jsonl"
    path.write_text("".join(json.dumps({"frame": i, "boxes": [[20, 10, 60, 110, 0.9]]}) + "\n" for i in range(10)))
    return Pipeline(hoe_model_tiny, ExternalBoxes(path), config=PipelineConfig(shared_pool=False),
                    warn_untrained=False)


def test_source_end_and_max_frames(pipe):
    w = ListWriter()
    assert isinstance(w, ResultWriter)
    s = run_stream(frames(4), pipe, [w])
    # the person is reported from its second detection (the tracker's birth rule): 3 person-frames of 4
    assert (s.status, s.frames, w.frames, s.persons, s.estimated) == (EXIT_OK, 4, [0, 1, 2, 3], 3, 3)
    w2 = ListWriter()
    s = run_stream(frames(10), pipe, [w2, None], max_frames=3)
    assert (s.status, s.frames, w2.frames) == (EXIT_OK, 3, [0, 1, 2])
    assert not w.closed  # the loop never closes what it did not open
    assert pipe.timer.count["write"] == 7 and pipe.timer.count["decode"] == 7


def test_broken_stream_keeps_every_frame_before_it(pipe):
    w = ListWriter()
    s = run_stream(frames(10, broken_at=5), pipe, [w])
    assert s.status == EXIT_BROKEN and s.frames == 5 and w.frames == [0, 1, 2, 3, 4]
    assert s.broken is not None and s.broken.frame_index == 5


def test_stop_request_finishes_the_frame_in_progress(pipe):
    w, stop = ListWriter(), StopFlag()

    def on_frame(n, result):
        if n == 2:
            stop.request("SIGINT")

    s = run_stream(frames(10), pipe, [w], stop=stop, on_frame=on_frame)
    assert s.status == EXIT_INTERRUPTED and s.frames == 2 and w.frames == [0, 1]
    with pytest.raises(KeyboardInterrupt):  # a second request means "now"
        stop.request("SIGINT")
