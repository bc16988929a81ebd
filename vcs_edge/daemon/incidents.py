"""Incidents: one event file per collision, would-stop, muted trip or fault.

The file holds the samples around the incident (the recorder's ``events.pre_s`` and
``events.post_s`` windows) and, in its metadata, what a person reviewing the stop asks: which
joints, the residue against the threshold, the state before and after, whether the stop frame
reached a bus, and what learning had set (docs/daemon.md, "Events"). Each file also becomes one
journal entry (:mod:`.journal`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any

from vcs_edge import __version__
from vcs_edge.config import Mode, RobotConfig
from vcs_edge.daemon.events import EventRecorder, IoWorker
from vcs_edge.daemon.journal import JournalEvents
from vcs_edge.daemon.profiles import Profiles
from vcs_edge.daemon.states import Input
from vcs_edge.daemon.stop_sender import StopSender
from vcs_edge.detector import Decision
from vcs_edge.frames import DaemonState, StopReason
from vcs_edge.learning import joint_learning
from vcs_edge.pipeline import Pipeline, Step


class Incidents:
    def __init__(
        self,
        config: RobotConfig,
        worker: IoWorker,
        counts: Counter[str],
        wall_clock: Callable[[], float],
        pipeline: Pipeline,
        stops: StopSender,
        profiles: Profiles,
    ) -> None:
        ev = config.events
        self.journal = JournalEvents.from_config(config.robot.name, ev.journal)
        self.recorder = EventRecorder(
            ev.dir,
            n_joints=config.n_joints,
            pre_s=ev.pre_s,
            post_s=ev.post_s,
            max_mb=ev.max_mb,
            base_meta={
                "robot": config.robot.name,
                "config": str(config.path),
                "config_hash": config.config_hash,
                "version": __version__,
                "n_joints": config.n_joints,
                "mode": config.mode.value,
            },
            worker=worker,
            on_written=self.journal,
        )
        self._counts = counts
        self._wall = wall_clock
        self._observe = config.mode is Mode.OBSERVE
        self._params = config.detector
        self._pipeline = pipeline
        self._stops = stops
        self._profiles = profiles

    def record(
        self,
        event: Input,
        before: DaemonState,
        after: DaemonState,
        reason: StopReason | None,
        decision: Decision | None,
        detail: str,
        now: float,
        *,
        last: Decision | None,
        step: Step | None,
    ) -> None:
        """An incident at clock ``now``: a TRIP (``decision`` the tripping sample's) or a FAULT.
        ``step`` is the last sample's (None: none yet), ``last`` the last tested decision (its
        applied bias goes into the learning summary)."""
        counts = self._counts
        if event is Input.TRIP:
            kind = "collision"
            if before is DaemonState.MUTED:
                kind = "muted-collision"
                counts["muted_trips"] += 1
            elif self._observe:
                kind = "would-stop"
            counts["collisions"] += 1
        else:
            kind = f"fault-{reason.name.lower().removeprefix('fault_')}" if reason else "fault"
        counts[f"event_{kind}"] += 1
        if decision is not None:
            last = decision
        stamp, placed = (0.0, 0.0) if step is None else (step.sample.t, step.t)
        meta: dict[str, Any] = {
            "reason": reason.name if reason else None,
            "state_before": before.name,
            "state_after": after.name,
            "profile": self._profiles.active,
            "detail": detail,
            "wall_time": self._wall(),
            "stop_sent": self._stops.last_sent,
            "stop_pending": self._stops.pending is not None,
            "learning": [
                j.as_json()
                for j in joint_learning(
                    self._pipeline.detector.export_state(),
                    self._params,
                    None if last is None else last.coll_bias,
                )
            ],
        }
        if decision is not None:  # the current sample's (a trip is decided on it)
            placed = decision.t
            meta.update(
                joints=list(decision.joints),
                residue=list(decision.residue),
                threshold=list(decision.s_coll),
                bias_generation=decision.bias_generation,
            )
        # The event's time is the frame stamp a user finds in a candump log; its pre- and
        # post-window run on the placed time (a stepped stamp cannot stretch them).
        self.recorder.trigger(kind, stamp, placed, now, meta)
