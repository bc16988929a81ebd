"""What a replay's summary says beyond its counts, the same for CSV and CAN-log replay.

:class:`Watch` follows the decision stream: the learning (when it started and finished, the
cycle-start markers it saw), the peak ratio |statistic|/threshold per joint over the tests that
ran (``Decision.ratio``: the level test's |R|/S_coll or the change test's, whichever is larger),
the last applied bias. :meth:`Watch.findings` turns the end of a run into warnings where the
output would mislead (:class:`ReplayWarning`): no frame matched the config, most samples or
frames rejected, a learning requested but never started or finished (and why), ``--adapt-at``
past the end, an interrupted run. The CLI prints each on stderr and lists them in the JSON
summary; ``--strict`` makes them exit 2.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from enum import Enum

from vcs_edge.detector import Decision, Detector, SensitivityState
from vcs_edge.learning import JointLearning, joint_learning

_INIT = SensitivityState.INIT
_LEARNING = (SensitivityState.INIT, SensitivityState.LEARNING)


class ReplayWarning(Enum):
    EMPTY = "empty"
    NO_FRAME_MATCHED = "no_frame_matched"
    NEVER_ARMED = "never_armed"
    MOST_REJECTED = "most_rejected"
    ADAPT_AFTER_END = "adapt_after_end"
    LEARNING_NOT_STARTED = "learning_not_started"
    LEARNING_UNFINISHED = "learning_unfinished"
    INTERRUPTED = "interrupted"
    TIME_OVERRULED = "time_overruled"  # frame stamps stepped, froze or bunched (CAN logs)


@dataclass(frozen=True, slots=True)
class Finding:
    kind: ReplayWarning
    message: str

    def as_json(self) -> dict[str, str]:
        return {"kind": self.kind.value, "message": self.message}


@dataclass(frozen=True, slots=True)
class LearningReport:
    """Where the learning stands at the end of a replay, and what it did per joint."""

    sensitivity: SensitivityState
    bias_generation: int
    started_t: float | None
    finished_t: float | None
    joints: tuple[JointLearning, ...]
    """The level test's (the paper's test on R)."""
    change_joints: tuple[JointLearning, ...] = ()
    """The change test's (D16); empty without one."""

    def as_json(self) -> dict[str, object]:
        return {
            "sensitivity": self.sensitivity.name,
            "bias_generation": self.bias_generation,
            "started_t": self.started_t,
            "finished_t": self.finished_t,
            "joints": [j.as_json() for j in self.joints],
            "change_joints": [j.as_json() for j in self.change_joints],
        }


@dataclass(frozen=True, slots=True)
class Peak:
    """The peak |R|/S_coll of one joint over the tested samples (1 = at the threshold)."""

    joint: int
    ratio: float
    t: float | None

    def as_json(self) -> dict[str, object]:
        return {"joint": self.joint, "peak_ratio": round(self.ratio, 4), "t": self.t}


class Watch:
    """Fed every decision of a replay (``feed``), in order."""

    def __init__(self, n_joints: int) -> None:
        self.n_joints = n_joints
        self.peak_ratio = [0.0] * n_joints
        self.peak_t: list[float | None] = [None] * n_joints
        self.learning_started_t: float | None = None
        self.learning_finished_t: float | None = None
        self.markers = 0  # cycle-start markers seen while learning
        self.last: Decision | None = None  # the last decision of a tested (not rejected) sample
        self.last_t: float | None = None
        self._generation: int | None = None

    def feed(self, d: Decision, cycle_start: bool) -> None:
        self.last_t = d.t
        state = d.sensitivity
        if state is _INIT and not d.rejected:  # the init service ran (Fig. 10)
            self.learning_started_t = d.t
            self.learning_finished_t = None
            self.markers = 0
            self._generation = d.bias_generation
        if state in _LEARNING:
            self.markers += cycle_start and not d.rejected
        elif (
            self.learning_finished_t is None
            and self._generation is not None
            and d.bias_generation != self._generation
        ):
            self.learning_finished_t = d.t  # the set service (LearningEnd)
        if d.rejected:
            return
        self.last = d
        if d.warming_up:
            return
        peak = self.peak_ratio
        # Decision.ratio: per joint, the largest |statistic|/threshold of the tests that ran.
        # A new peak is rare: any() over map() finds out without a Python loop.
        if any(map(operator.gt, d.ratio, peak)):
            for j, ratio in enumerate(d.ratio):
                if ratio > peak[j]:
                    peak[j] = ratio
                    self.peak_t[j] = d.t

    # --- the end of the run ------------------------------------------------------------------

    def learning(self, detector: Detector) -> LearningReport:
        last = self.last
        state = detector.export_state()
        return LearningReport(
            detector.sensitivity,
            detector.bias_generation,
            self.learning_started_t,
            self.learning_finished_t,
            joint_learning(state, detector.params, last.coll_bias if last else None),
            joint_learning(state, detector.params, last.change_bias if last else None, change=True),
        )

    def peaks(self) -> tuple[Peak, ...]:
        return tuple(
            Peak(j + 1, r, t)
            for j, (r, t) in enumerate(zip(self.peak_ratio, self.peak_t, strict=True))
        )

    def findings(
        self,
        detector: Detector,
        *,
        samples: int,
        rejected_samples: int,
        adapt_at: float | None,
        marker_source: str | None,
        missing_marker: str,
        interrupted: bool,
        frames: int | None = None,
        rejected_frames: int = 0,
        unarmed_samples: int = 0,
    ) -> list[Finding]:
        """``marker_source``: where cycle-start markers come from (``None``: nowhere, and
        ``missing_marker`` says why); ``frames``: CAN-log replay only."""
        out: list[Finding] = []

        def add(kind: ReplayWarning, text: str) -> None:
            out.append(Finding(kind, text))

        if interrupted:
            add(ReplayWarning.INTERRUPTED, "interrupted: the summary covers only the part replayed")
        if frames is not None:
            if frames == 0:
                add(ReplayWarning.EMPTY, "the log holds no CAN frame")
            elif samples == 0 and unarmed_samples == 0:
                add(
                    ReplayWarning.NO_FRAME_MATCHED,
                    f"none of the {frames} frames made a sample with this config "
                    f"({rejected_frames} rejected): is it the robot's config and DBC?",
                )
            elif samples == 0:
                add(ReplayWarning.NEVER_ARMED, "the robot is never armed in this log: no test ran")
            elif rejected_frames > frames / 2:
                add(
                    ReplayWarning.MOST_REJECTED,
                    f"{rejected_frames} of {frames} frames rejected: check the config's "
                    "signal mapping against this log",
                )
        elif samples == 0:
            add(ReplayWarning.EMPTY, "the file holds no data row")
        if samples and rejected_samples > samples / 2:
            add(
                ReplayWarning.MOST_REJECTED,
                f"{rejected_samples} of {samples} samples rejected (missing, non-finite or "
                "out-of-range values): most of the run was not tested",
            )
        last_t = self.last_t
        if adapt_at is not None and (last_t is None or last_t < adapt_at):
            end = "no sample" if last_t is None else f"the last sample is at {last_t:.3f} s"
            add(
                ReplayWarning.ADAPT_AFTER_END,
                f"--adapt-at {adapt_at:g} s is past the end ({end}): no learning was requested",
            )
        elif adapt_at is not None and self.learning_started_t is None:
            add(
                ReplayWarning.LEARNING_NOT_STARTED,
                f"the learning requested at {adapt_at:g} s never started (the sample then "
                "was rejected, or the robot was not armed)",
            )
        elif adapt_at is not None and detector.sensitivity in _LEARNING:
            add(
                ReplayWarning.LEARNING_UNFINISHED,
                "learning requested but never finished: "
                + self._why_unfinished(detector, marker_source, missing_marker),
            )
        return out

    def _why_unfinished(
        self, detector: Detector, marker_source: str | None, missing_marker: str
    ) -> str:
        p = detector.params
        assert self.learning_started_t is not None and self.last_t is not None
        into = self.last_t - self.learning_started_t
        if p.learning_time_s is not None:
            return f"the file ends {into:.2f} s into the {p.learning_time_s:g} s learning"
        if p.cycle_length_s is not None:
            need = p.learning_cycles * p.cycle_length_s
            return f"the file ends {into:.2f} s into the {need:g} s learning"
        need = p.learning_cycles + 1
        if self.markers == 0:
            if marker_source is None:
                return f"no cycle-start marker: {missing_marker}, or learn for --learning-time S"
            return f"no cycle-start marker after the request ({marker_source} is never set)"
        return (
            f"the file ends after {self.markers} of the {need} cycle-start markers the "
            f"learning of {p.learning_cycles} cycles needs (too short)"
        )


__all__ = ["Finding", "LearningReport", "Peak", "ReplayWarning", "Watch"]
