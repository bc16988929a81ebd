"""The profiles: the learned detector state of each of ``protocol.n_profiles`` profiles.

Loaded at start (the active one is restored), switched by a PROFILE command, saved in the
background by :class:`~vcs_edge.daemon.store.StateStore` when it changed: at once on a new
bias generation or sensitivity state, otherwise at most every ``state.save_interval_s``; and
synchronously at shutdown. Without ``persist`` (a replay, a test), profiles live in memory.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable

from vcs_edge.config import RobotConfig
from vcs_edge.daemon.events import IoWorker
from vcs_edge.daemon.store import Commissioning, StateStore
from vcs_edge.detector import Detector, DetectorState, SensitivityState

log = logging.getLogger("vcs_edge.daemon")


class Profiles:
    def __init__(
        self,
        config: RobotConfig,
        fresh: DetectorState,
        worker: IoWorker,
        wall_clock: Callable[[], float],
        *,
        persist: bool,
    ) -> None:
        self._n_profiles = config.protocol.n_profiles
        self._save_interval_s = config.state.save_interval_s
        self._worker = worker
        self._wall = wall_clock
        self.store: StateStore | None = (
            StateStore(
                config.state.dir, config.config_hash, config.n_joints, config.state.coll_bias_max_a
            )
            if persist
            else None
        )
        self.fresh = fresh  # Coll_bias0: a profile never learned
        self.active = 0
        self._states: dict[int, DetectorState] = {}
        self.learning_interrupted: list[int] = []
        self.commissioning: dict[int, Commissioning] = {}
        """Per profile, its first learning: the reference of the wear alert (metrics)."""
        self.rejected = 0  # profile files refused at start
        self._saved: DetectorState | None = None
        self._saved_key: tuple[int, SensitivityState] | None = None
        self._next_save = 0.0

    def load(self, detector: Detector, counts: Counter[str], now: float) -> None:
        """Load every profile's file and restore the active profile into ``detector``."""
        store = self.store
        if store is not None:
            report = store.load(self._n_profiles)
            self._states = dict(report.states)
            self.active = report.active_profile
            self.learning_interrupted = list(report.interrupted)
            counts["state_corrupt"] += len(report.corrupt)
            counts["state_stale"] += len(report.stale)
            # profiles that run from Coll_bias0 although a file was there (daemon.json only
            # picks the active profile: its loss rejects no learned state)
            self.rejected = (
                sum(p.name.startswith("profile-") for p in report.corrupt)
                + len(report.stale)
                + len(report.errors)
            )
            counts["learning_interrupted"] += len(report.interrupted)
            self.commissioning = store.load_commissioning(self._n_profiles)
        state = self._states.get(self.active)
        if state is not None:
            detector.restore_state(state)
            self._mark_saved(detector)
            log.info(
                "profile %d: learned state loaded (bias generation %d)",
                self.active,
                state.bias_generation,
            )
        self._next_save = now + self._save_interval_s

    def switch(self, profile: int, detector: Detector) -> None:
        """Save the active profile, restore ``profile`` (Coll_bias0 if it never learned)."""
        if profile == self.active:
            return
        current = detector.export_state()
        self._states[self.active] = current
        self._save(self.active, current)
        new = self._states.get(profile, self.fresh)
        detector.restore_state(new)
        self.active = profile
        self._mark_saved(detector)
        store = self.store
        if store is not None:
            self._worker.submit(lambda: store.save_active(profile))
        log.info("profile %d active (bias generation %d)", profile, new.bias_generation)

    def deadline(self) -> float:
        return self._next_save

    def maybe_save(self, detector: Detector, now: float) -> None:
        key = (detector.bias_generation, detector.sensitivity)
        if key == self._saved_key and now < self._next_save:
            return
        self._next_save = now + self._save_interval_s
        self._saved_key = key
        state = detector.export_state()
        if state != self._saved:
            self._saved = state
            self._states[self.active] = state
            self._save(self.active, state)

    def save_now(self, detector: Detector) -> None:
        """The final save (shutdown), synchronous."""
        store = self.store
        if store is not None:
            store.save(self.active, detector.export_state(), self._wall())
            store.save_active(self.active)

    def _mark_saved(self, detector: Detector) -> None:
        self._saved = detector.export_state()
        self._saved_key = (detector.bias_generation, detector.sensitivity)

    def _save(self, profile: int, state: DetectorState) -> None:
        store = self.store
        if store is None:
            return
        wall = self._wall()
        self._worker.submit(lambda: store.save(profile, state, wall))
        if (
            profile not in self.commissioning
            and state.bias_generation >= 1
            and all(j.learned for j in state.joints)
        ):
            # The profile's first learning: the reference its wear is measured against.
            self.commissioning[profile] = Commissioning(
                tuple(j.coll_ident for j in state.joints), state.bias_generation, wall
            )
            records = dict(self.commissioning)
            self._worker.submit(lambda: store.save_commissioning(records))
