"""The paper's confidence gate (best of the last 5 estimates, none under ``min_confidence``) through the whole
``Pipeline`` and through ``hoe-infer --min-confidence``, not only on the class (tests/hoe/test_temporal.py).

- Pipeline: a HOE Session (the Session protocol of runtime/engine/session.py) that answers a scripted
  (bin, confidence) per call; the expected ``gated_deg`` of every frame is worked out by hand below.
- CLI: an ONNX model whose confidence and angle grow with the crop's brightness; the first estimated frame
  is dark (confidence under --min-confidence): it is flagged and its angle never appears as ``gated_deg``.

Both ask for the paper's gate explicitly (``temporal="paper"`` / ``--temporal paper``) where this branch has
that setting (the default filter may change; the paper's gate stays selectable)."""
from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np

from runtime.hoe.estimator import HoeEstimator
from runtime.pipeline import Pipeline, PipelineConfig
from runtime.types import Detections, Frame

from conftest import REPO
from tiny_models import AnsweringSession, brightness_model

# the paper's rule, fed on every frame (the gate's window counts HOE frames; the default cadence is every:3)
PAPER = {"temporal": "paper", "hoe_schedule": "all"}

# (bin, confidence) the fake model answers, one per HOE call (one person, so one call per estimated frame)
SCRIPT = [(2, 0.50), (4, 0.90), (6, 0.20), (8, 0.60), (10, 0.95), (12, 0.10), (14, 0.85), (16, 0.25),
          (18, 0.85), (20, 0.30), (22, 0.99), (24, 0.10), (26, 0.10), (28, 0.10), (30, 0.10), (32, 0.10)]
MIN_CONF = 0.3
# By hand (bin/confidence), window = this and the 4 previous estimates, those under 0.3 never used, a tie to
# the newer one:
#  e0 [2/.5] -> 2;  e1 +4/.9 -> 4;  e2 +6/.2 (under) -> 4;  e3 +8/.6 -> 4;  e4 +10/.95 -> 10;
#  e5..e8: 10/.95 (e4) stays in the window (e5 .10 under, e6 .85, e7 .25 under, e8 .85);
#  e9 window e5..e9: e6 .85 and e8 .85 tie -> the newer, 18 (e9 is exactly .30: usable, not the best);
#  e10 +22/.99 -> 22, kept while e10 is in the window (e11..e14, all .10);
#  e15 window e11..e15: all under 0.3 -> no gated angle.
EXPECTED_BINS = [2, 4, 4, 4, 10, 10, 10, 10, 10, 18, 22, 22, 22, 22, 22, None]
UNDER = {2, 5, 7, 11, 12, 13, 14, 15}


class ScriptedSession(AnsweringSession):
    """The real file's inputs, outputs and metadata; each call answers the next scripted estimate (a one-hot
    orientation at that bin and that confidence) for every crop of the call."""

    def __init__(self, inner, script):
        super().__init__(inner)
        self.script, self.calls = list(script), 0

    def answer(self, n):
        k, conf = self.script[min(self.calls, len(self.script) - 1)]
        self.calls += 1
        probs = np.zeros((n, 72), np.float32)
        probs[:, k] = 1.0
        return probs, np.full(n, conf)


class OnePerson:
    def __call__(self, frame):
        return Detections(np.array([[100, 40, 180, 220]], np.float32), np.array([0.9], np.float32))

    def warmup(self, frame_hw, runs=2):
        pass


def test_best_of_5_gate_through_the_pipeline_by_hand(hoe_model_tiny):
    from runtime.engine.session import make_session

    session = ScriptedSession(make_session(hoe_model_tiny), SCRIPT)
    est = HoeEstimator(hoe_model_tiny, session=session, warn_untrained=False)
    pipe = Pipeline(est, OnePerson(), config=PipelineConfig(min_confidence=MIN_CONF, shared_pool=False, **PAPER))
    img = np.full((240, 320, 3), 90, np.uint8)
    results = [pipe.process(Frame(image=img, index=i, time_s=i / 10)) for i in range(40)]
    estimated = [r.persons[0] for r in results if r.persons and r.persons[0].deg is not None]
    assert len(estimated) >= len(SCRIPT)
    offset = est.meta.bin_offset_deg  # where the metadata puts a bin's centre (docs/onnx_contract.md)
    for e, (p, (k, conf), want) in enumerate(zip(estimated, SCRIPT, EXPECTED_BINS)):
        assert p.deg == 5.0 * k and abs(p.confidence - conf) < 1e-6, e
        if want is None:
            assert p.gated_deg is None, e
        else:
            assert abs(p.gated_deg - (5.0 * want + offset)) < 1e-6, (e, p.gated_deg, want)
        assert ("below_min_confidence" in p.flags) == (e in UNDER), (e, p.flags)


def test_cli_min_confidence_estimate_is_never_the_gated_angle(tmp_path):
    """Frames 0-9 of a lossless image folder, one person box; frame 1 (the track's first estimate: tracks are
    confirmed on their second detection) is dark, the others bright. With --min-confidence 0.5 the dark
    estimate (confidence ~0.0x) is flagged below_min_confidence, has no gated angle on its own frame, and its
    angle is never any frame's gated_deg; every later gated angle is a bright frame's."""
    images = tmp_path / "img"
    images.mkdir()
    grey = [200, 20, 200, 210, 190, 220, 200, 205, 215, 195]
    for i, g in enumerate(grey):
        cv2.imwrite(str(images / f"{i:02d}.png"), np.full((240, 320, 3), g, np.uint8))
    boxes = tmp_path / "b.jsonl"
    boxes.write_text("".join(json.dumps({"frame": i, "boxes": [[80, 20, 240, 230, 0.9]]}) + "\n" for i in range(10)))
    out = tmp_path / "o.jsonl"
    argv = ["--images", str(images), "--fps", "10", "--boxes", str(boxes), "--model",
            str(brightness_model(tmp_path / "m.onnx")), "--min-confidence", "0.5", "--output-json", str(out),
            "--quiet", "--hoe-schedule", "all"]
    from runtime.cli import build_parser

    if "--temporal" in build_parser()._option_string_actions:
        argv += ["--temporal", "paper"]
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", *argv], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    persons = {r["frame"]: r["persons"][0] for r in map(json.loads, out.read_text().splitlines()) if r["persons"]}
    dark = persons[1]
    assert dark["confidence"] < 0.5 and "below_min_confidence" in dark["flags"] and dark["gated_deg"] is None
    bright = {f: p for f, p in persons.items() if f != 1}
    assert len(bright) >= 8 and all(p["confidence"] >= 0.5 for p in bright.values())
    assert all(abs(p["deg_continuous"] - dark["deg_continuous"]) > 20 for p in bright.values())  # distinct
    gated = [p["gated_deg"] for f, p in sorted(bright.items())]
    assert None not in gated
    assert all(abs(g - dark["deg_continuous"]) > 1 for g in gated)
    bright_angles = [p["deg_continuous"] for p in bright.values()]
    assert all(min(abs(g - a) for a in bright_angles) < 0.02 for g in gated)
