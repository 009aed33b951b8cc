"""Which persons get HOE on a frame, and the frame budget that thins detection and HOE to keep a frame rate.

A ``HoeSchedule`` picks, per frame, the track ids whose crops go to the model (``all``, ``every:K``,
``rr:N``, ``uncertain:N``, ``follow:N``: ``parse_schedule``); the others are predicted by their heading
filter. ``FrameBudget`` (``--target-fps``) chooses from measured stage times how often the detector runs,
how many crops a HOE frame has and on which frames HOE runs at all. ``runtime.pipeline.Pipeline`` applies
both; what each schedule costs in heading MAE: bench/README.md, section HOE rate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from runtime.errors import HoeError

# the default HOE cadence (parse_schedule): every person on every frame. "every:2" and "every:3" lag fast turns in
# place: a choice for a slow CPU (--target-fps uses every:3 as its bound), not the default; the figures:
# docs/heading_filter.md, section HOE cadence.
DEFAULT_HOE_SCHEDULE = "all"


def choose_round_robin(track_ids: list[int], last_estimated: dict[int, int], budget: int | None) -> list[int]:
    """The ids to estimate this frame: all when they fit the budget, else the ``budget`` ids whose last
    estimate is oldest (never-estimated ids first, ties by id). With P persons and budget B every person
    is estimated once every ceil(P / B) frames."""
    if budget is None or len(track_ids) <= budget:
        return list(track_ids)
    order = sorted(track_ids, key=lambda i: (last_estimated.get(i, -1), i))
    return sorted(order[:budget])


@dataclass
class ScheduleState:
    """What a HOE schedule may look at when it picks this frame's persons."""

    frame: int  # the Pipeline's frame ordinal (0-based)
    last_estimated: dict[int, int]  # track id -> ordinal of its last estimate (absent: never estimated)
    std_deg: dict[int, float | None]  # track id -> its heading filter's 1-sigma before this frame (None: no filter)
    target_id: int | None = None  # the followed person of the previous frame (robot stage), if any


@runtime_checkable
class HoeSchedule(Protocol):
    """Which of this frame's tracks get HOE (``choose`` returns their ids); the others coast their filters.
    ``PipelineConfig.hoe_schedule`` names one (``parse_schedule``); a robot may pass its own object."""

    def choose(self, track_ids: list[int], state: ScheduleState) -> list[int]: ...


class EveryFrame:
    """Every person on every frame (``all``)."""

    def choose(self, track_ids, state):
        return list(track_ids)


@dataclass(frozen=True)
class EveryKth:
    """Each person on every k-th frame, staggered by track id ((frame + id) mod k == 0) so the crops spread
    over the frames; a person never estimated, or not for k frames (a skipped crop), goes now."""

    k: int

    def choose(self, track_ids, state):
        return [i for i in track_ids if (state.frame + i) % self.k == 0 or i not in state.last_estimated
                or state.frame - state.last_estimated[i] >= self.k]


@dataclass(frozen=True)
class RoundRobin:
    """``n`` persons a frame, the longest unestimated first (``choose_round_robin``)."""

    n: int

    def choose(self, track_ids, state):
        return choose_round_robin(track_ids, state.last_estimated, self.n)


@dataclass(frozen=True)
class MostUncertain:
    """``n`` persons a frame: never estimated first, then the largest filter 1-sigma (the filter's own
    prediction of how wrong it is by now), ties to the longest unestimated."""

    n: int

    def choose(self, track_ids, state):
        def key(i):
            std = state.std_deg.get(i)
            return (i in state.last_estimated, -(math.inf if std is None else std), state.last_estimated.get(i, -1), i)
        return sorted(sorted(track_ids, key=key)[:self.n])


@dataclass(frozen=True)
class FollowFirst:
    """The followed person on every frame, plus ``n`` others round-robin (the previous frame's target; none
    yet: ``n`` + 1 round-robin)."""

    n: int

    def choose(self, track_ids, state):
        target = state.target_id if state.target_id in track_ids else None
        others = [i for i in track_ids if i != target]
        chosen = choose_round_robin(others, state.last_estimated, self.n + (1 if target is None else 0))
        return sorted(chosen + ([] if target is None else [target]))


class OthersFirst:
    """One person other than the followed one, round-robin (the followed person when it is alone): the frame
    budget's turn for the others when only one crop fits (``FrameBudget.schedule_for``)."""

    def choose(self, track_ids, state):
        others = [i for i in track_ids if i != state.target_id]
        return choose_round_robin(others or list(track_ids), state.last_estimated, 1)


SCHEDULES = ("all", "every:K", "rr:N", "uncertain:N", "follow:N")


def parse_schedule(text: str) -> HoeSchedule:
    """``all`` | ``every:K`` | ``rr:N`` | ``uncertain:N`` | ``follow:N`` (K >= 1 frames, N >= 1 persons a
    frame, N >= 0 for follow) -> the schedule object; HoeError for anything else."""
    name, _, arg = str(text).partition(":")
    try:
        if name == "all" and not arg:
            return EveryFrame()
        value = int(arg)
        if name == "every" and value >= 1:
            return EveryKth(value)
        if name == "rr" and value >= 1:
            return RoundRobin(value)
        if name == "uncertain" and value >= 1:
            return MostUncertain(value)
        if name == "follow" and value >= 0:
            return FollowFirst(value)
    except ValueError:
        pass
    raise HoeError(f"HOE schedule {text!r} is not one of {', '.join(SCHEDULES)} (K >= 1, N >= 1; follow:N >= 0)")


# ---------------------------------------------------------------- the frame budget (--target-fps)

@dataclass
class BudgetPlan:
    detect_every: int  # K: the detector on every K-th frame
    crops: int | None  # N: persons with HOE on a frame that has HOE (None: every person)
    hoe_every: float = 1.0  # E: HOE on one frame in E on average (the others only predict); > 1 when one crop
    # a frame does not fit


BUDGET_HEADROOM = 0.97  # FrameBudget plans to this share of the frame time (its docstring says why)


class FrameBudget:
    """A frame budget (``PipelineConfig.target_fps``, ``hoe-infer --target-fps N``): how often the detector
    runs, how many persons get HOE on a frame and, when not even one crop a frame fits, on which frames HOE runs
    at all; chosen from the stage times measured while running.

    Costs (milliseconds, exponential moving averages of what the pipeline measured, weight ``smoothing`` for
    the newest frame): D a detector call, C one HOE crop (the HOE stage's time over its crops; a model call costs
    about the same per crop at the batch sizes a frame has), F the rest of a frame (tracking, cropping,
    smoothing, the robot stage: whatever ``Pipeline.process`` took besides detection and HOE, plus the time
    between the end of one call and the start of the next, where the stream loop decodes the next frame and the
    writers run; a gap longer than half the budget is a source waiting for its next frame and counts 0). With
    the detector on every K-th frame, N crops on every E-th frame, a frame costs on average D / K + F + N C / E,
    and the budget is
    B = HEADROOM x 1000 / target_fps (HEADROOM = 0.97: the averages lag a frame's cost that varies, and the
    first frame measures every stage at once; without it 25 FPS ran at 24.5 on vtest.avi). The room left for
    HOE at detector rate K is R(K) = B - D / K - F. The plan:

        N(K) = floor(R(K) / C),  K = min{K : N(K) >= 1},  N = min(N(K), persons),  E = 1;

    when no K lets a crop fit on every frame: K = max_detect_every, N = 1 and E = C / R(K), at least 1 and at most
    ``max_hoe_every`` (also when R(K) <= 0): HOE then runs on one frame in E on average, each frame adding 1 / E
    to a credit that a HOE frame spends (so E = 2.5 runs frames 0, 3, 5, 8, 10, ...: the budget used exactly,
    not rounded up to a whole cadence), and the filters predict the frames between (what that costs in
    heading MAE: bench/README.md, section HOE rate). The persons get HOE by ``FollowFirst(N -
    1)``: the followed person on every HOE frame, the others round-robin. When only one crop fits (N = 1), every
    k-th HOE frame goes to the others instead (``OthersFirst``, round-robin), so they are not starved, with k
    as small as keeps the followed person's own cadence within ``max_hoe_every`` (M) frames: its HOE then comes
    every E k / (k - 1) frames, so k = max(``others_every``, ceil(M / (M - E))) while E < M, and no turn for
    the others once E = M (with a 70 ms crop in a 40 ms frame, E = 2.33 and k = 5: the target every 2.9
    frames, each of 3 others about every 35). Until a stage has been measured the
    plan is K = 1 and every person, so the first frames measure everything. Each frame's decision is in its JSON
    line (``FrameResult.ran``: whether the detector ran, how many crops, the plan's K, N and E).
    """

    def __init__(self, target_fps: float, max_detect_every: int = 4, smoothing: float = 0.2,
                 max_hoe_every: int = 3, others_every: int = 3, headroom: float = BUDGET_HEADROOM):
        if not (target_fps > 0 and math.isfinite(target_fps)):
            raise ValueError(f"target_fps must be a positive number, got {target_fps}")
        if max_detect_every < 1 or max_hoe_every < 1:
            raise ValueError(f"max_detect_every and max_hoe_every must be >= 1, got {max_detect_every}, "
                             f"{max_hoe_every}")
        if not 0.0 < headroom <= 1.0:
            raise ValueError(f"headroom must be in (0, 1], got {headroom}")
        self.budget_ms = float(headroom) * 1000.0 / float(target_fps)
        self.max_detect_every = int(max_detect_every)
        self.max_hoe_every = int(max_hoe_every)
        self.others_every = int(others_every)
        self._single_crop_frames = 0  # HOE frames planned with one crop (every others_every-th: the others' turn)
        self.smoothing = float(smoothing)
        self.detect_ms: float | None = None
        self.crop_ms: float | None = None
        self.other_ms: float | None = None
        self._since_detect: int | None = None  # frames since the detector last ran (None: never)
        self._hoe_credit = 1.0  # HOE runs when this reaches 1 (1 / E added each frame; the first frame runs)

    def _ewma(self, old: float | None, new: float) -> float:
        return new if old is None else (1.0 - self.smoothing) * old + self.smoothing * new

    def observe(self, detect_ms: float | None, hoe_ms: float | None, crops: int, other_ms: float) -> None:
        """One frame's measured times: the detector's (None: it did not run), the HOE stage's for ``crops``
        crops (None or 0 crops: no HOE), and the rest of the frame."""
        if detect_ms is not None:
            self.detect_ms = self._ewma(self.detect_ms, detect_ms)
        if hoe_ms is not None and crops > 0:
            self.crop_ms = self._ewma(self.crop_ms, hoe_ms / crops)
        self.other_ms = self._ewma(self.other_ms, max(other_ms, 0.0))

    def plan(self, persons: int) -> BudgetPlan:
        if self.detect_ms is None or self.crop_ms is None or self.other_ms is None:
            return BudgetPlan(1, None)
        for k in range(1, self.max_detect_every + 1):
            room = self.budget_ms - self.detect_ms / k - self.other_ms
            n = math.floor(room / self.crop_ms) if self.crop_ms > 0 else persons
            if n >= 1:
                return BudgetPlan(k, max(1, min(n, max(persons, 1))))
        every = self.crop_ms / room if room > 0 else float(self.max_hoe_every)
        return BudgetPlan(self.max_detect_every, 1, min(max(every, 1.0), float(self.max_hoe_every)))

    def detect_now(self, plan: BudgetPlan) -> bool:
        """Whether the detector runs on this frame under ``plan`` (K frames since it last ran, or never)."""
        run = self._since_detect is None or self._since_detect + 1 >= plan.detect_every
        self._since_detect = 0 if run else self._since_detect + 1
        return run

    def schedule_for(self, plan: BudgetPlan) -> HoeSchedule:
        """Who gets this HOE frame's crops under ``plan`` (call once per frame that runs HOE; see the class
        docstring): ``FollowFirst(N - 1)``, and when N = 1 every k-th such frame ``OthersFirst``."""
        m, e = float(self.max_hoe_every), plan.hoe_every
        if plan.crops == 1 and self.others_every > 1 and e < m - 1e-9:
            k = max(self.others_every, math.ceil(m / (m - e) - 1e-9))
            self._single_crop_frames += 1
            if self._single_crop_frames % k == 0:
                return OthersFirst()
        return FollowFirst(max((plan.crops or 1) - 1, 0))

    def hoe_now(self, plan: BudgetPlan) -> bool:
        """Whether HOE runs on this frame under ``plan`` (the credit of the class docstring)."""
        run = self._hoe_credit >= 1.0 - 1e-9
        # below 1 + 1 / E always, so HOE at most once a frame and no backlog after a cadence change
        self._hoe_credit = (self._hoe_credit - 1.0 if run else self._hoe_credit) + 1.0 / plan.hoe_every
        return run
