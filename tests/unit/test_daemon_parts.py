"""The daemon's parts at their own interfaces, with real collaborators (configs/ns12.yaml, its
protocol, a real detector, pipeline and state store): the heartbeat, the profiles, the input
watch, the mute, the state machine's table and its actions (machine.py). The stop sender and
bus health have their own files (test_stop_sender.py, test_bus_health.py)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
from collections import Counter
from pathlib import Path

import can
import pytest

from vcs_edge.config import Mode, RobotConfig, load_config
from vcs_edge.daemon import Daemon
from vcs_edge.daemon.bus_health import BusHealth
from vcs_edge.daemon.events import IoWorker
from vcs_edge.daemon.heartbeat import Heartbeat
from vcs_edge.daemon.input_watch import SUSPECT_WINDOW_S, InputWatch
from vcs_edge.daemon.mute import Mute, MuteBudget
from vcs_edge.daemon.profiles import Profiles
from vcs_edge.daemon.states import Action, Input, rule, transition
from vcs_edge.daemon.supervisor import RateLimitedLog
from vcs_edge.detector import Detector, DetectorState, SensitivityState
from vcs_edge.frames import DaemonState, Status, StatusCounters, StopReason
from vcs_edge.pipeline import Pipeline

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
CONFIG = load_config(CONFIGS / "ns12.yaml")
T0 = 100.0


def ratelog() -> RateLimitedLog:
    return RateLimitedLog(logging.getLogger("test.daemon_parts"), 10.0)


# --- heartbeat ---------------------------------------------------------------------------------


class HeartbeatRig:
    def __init__(self, config: RobotConfig = CONFIG) -> None:
        self.protocol = config.protocol_frames()
        self.taken: list[tuple[float, can.Message]] = []
        self.now = 0.0
        self.counts: Counter[str] = Counter()
        self.bus = BusHealth(
            lambda msg: self.taken.append((self.now, msg)),
            config.supervision,
            self.counts,
            ratelog(),
            lambda t: None,
        )
        self.bus.opened(T0)
        self.status_asked: list[float] = []
        self.heartbeat = Heartbeat(
            self.protocol, config.protocol, self.bus, self._status, self._counters
        )

    def _status(self, now: float) -> Status:
        self.status_asked.append(now)
        return Status(
            state=DaemonState.MONITORING,
            sensitivity=SensitivityState.IDLE,
            armed=True,
            profile=3,
            bias_generation=7,
            counter=self.heartbeat.status_counter,
        )

    def _counters(self) -> StatusCounters:
        return StatusCounters(
            frames=1234, rejected=5, incomplete=2, counter=self.heartbeat.counters_counter
        )

    def run(self, t_end: float, step_ms: int = 1) -> None:
        """Polls every ``step_ms`` from T0 to ``t_end`` (ms-exact times)."""
        n = round((t_end - T0) * 1000 / step_ms)
        for i in range(n + 1):
            self.now = T0 + i * step_ms / 1000
            self.heartbeat.poll(self.now)

    def times(self, frame_id: int) -> list[float]:
        return [t for t, m in self.taken if m.arbitration_id == frame_id]


def test_heartbeat_sends_status_and_counters_at_their_rates() -> None:
    rig = HeartbeatRig()
    rig.heartbeat.start(T0)
    assert rig.heartbeat.deadline() == T0
    rig.run(T0 + 2.0)
    status_t = rig.times(rig.protocol.status.frame_id)
    counters_t = rig.times(rig.protocol.counters.frame_id)
    status_period = 1 / CONFIG.protocol.status_rate_hz
    counters_period = 1 / CONFIG.protocol.counters_rate_hz
    assert status_t[0] == T0 and counters_t[0] == T0  # both at start
    # one poll step (1 ms) of slack: a frame is due at the first poll at or after its time
    assert len(status_t) in (round(2.0 / status_period), round(2.0 / status_period) + 1)
    for a, b in itertools.pairwise(status_t):
        assert status_period - 1e-9 <= b - a <= status_period + 0.001 + 1e-9
    assert len(counters_t) in (round(2.0 / counters_period), round(2.0 / counters_period) + 1)
    for a, b in itertools.pairwise(counters_t):
        assert counters_period - 1e-9 <= b - a <= counters_period + 0.001 + 1e-9


def test_heartbeat_frames_decode_with_their_own_alive_counters() -> None:
    rig = HeartbeatRig()
    rig.heartbeat.start(T0)
    rig.run(T0 + 2.0)
    p = rig.protocol
    statuses = [p.decode_status(m) for _, m in rig.taken if m.arbitration_id == p.status.frame_id]
    counters = [
        p.decode_counters(m) for _, m in rig.taken if m.arbitration_id == p.counters.frame_id
    ]
    assert [s.counter for s in statuses] == [i % 16 for i in range(len(statuses))]
    assert [c.counter for c in counters] == list(range(len(counters)))
    assert {(s.state, s.profile, s.bias_generation, s.armed) for s in statuses} == {
        (DaemonState.MONITORING, 3, 7, True)
    }
    assert {(c.frames, c.rejected, c.incomplete) for c in counters} == {(1234, 5, 2)}
    assert rig.heartbeat.status_counter == len(statuses)
    assert rig.status_asked == rig.times(p.status.frame_id)  # the status as of its send


def test_heartbeat_soon_sends_the_status_at_the_next_poll_only() -> None:
    rig = HeartbeatRig()
    rig.heartbeat.start(T0)
    rig.now = T0
    rig.heartbeat.poll(T0)
    status_id = rig.protocol.status.frame_id
    period = 1 / CONFIG.protocol.status_rate_hz
    assert rig.heartbeat.deadline() == pytest.approx(T0 + period)
    rig.now = t = T0 + period / 5
    rig.heartbeat.poll(t)
    assert len(rig.times(status_id)) == 1  # not due yet
    rig.heartbeat.soon(t)
    assert rig.heartbeat.deadline() == t
    rig.heartbeat.poll(t)
    assert rig.times(status_id) == [T0, t]
    # the period runs from the soon frame; the counters frame is untouched by it
    assert rig.heartbeat.deadline() == pytest.approx(t + period)
    assert len(rig.times(rig.protocol.counters.frame_id)) == 1


def test_heartbeat_counters_advance_through_a_failing_bus() -> None:
    rig = HeartbeatRig()
    bus = BusHealth(_raise, CONFIG.supervision, rig.counts, ratelog(), lambda t: None)
    bus.opened(T0)
    hb = Heartbeat(rig.protocol, CONFIG.protocol, bus, rig._status, rig._counters)
    rig.heartbeat = hb
    hb.start(T0)
    hb.poll(T0)
    hb.poll(T0 + 1.0)
    assert hb.status_counter == 2 and hb.counters_counter == 2
    assert rig.counts["send_failures"] == 4


def _raise(msg: can.Message) -> None:
    raise can.CanOperationError("bus down")


# --- profiles ----------------------------------------------------------------------------------


def fresh_state(config: RobotConfig = CONFIG) -> DetectorState:
    return Detector(config.n_joints, config.detector).export_state()


def learned_state(generation: int, config: RobotConfig = CONFIG) -> DetectorState:
    """A state as a learning leaves it: every joint learned, a bias above Coll_bias0."""
    fresh = fresh_state(config)
    return dataclasses.replace(
        fresh,
        bias_generation=generation,
        joints=tuple(
            dataclasses.replace(
                j,
                coll_bias=j.coll_bias + 0.25 * (i + 1),
                coll_ident=0.1 * (i + 1),
                learned=True,
            )
            for i, j in enumerate(fresh.joints)
        ),
    )


def detector_with(state: DetectorState, config: RobotConfig = CONFIG) -> Detector:
    detector = Detector(config.n_joints, config.detector)
    detector.restore_state(state)
    return detector


def in_dir(tmp_path: Path) -> RobotConfig:
    return dataclasses.replace(CONFIG, state=dataclasses.replace(CONFIG.state, dir=tmp_path))


def test_learned_state_round_trips_through_a_detector() -> None:
    state = learned_state(2)
    assert detector_with(state).export_state() == state  # what the profile tests rely on
    assert state != fresh_state()


def test_profiles_in_memory_switch_restores_fresh_state_for_an_unlearned_profile() -> None:
    worker = IoWorker(threaded=False)
    profiles = Profiles(CONFIG, fresh_state(), worker, lambda: 1.0, persist=False)
    assert profiles.store is None
    detector = Detector(CONFIG.n_joints, CONFIG.detector)
    profiles.load(detector, Counter(), T0)
    learned = learned_state(3)
    detector.restore_state(learned)  # profile 0 learned
    profiles.switch(1, detector)
    assert profiles.active == 1
    assert detector.export_state() == fresh_state()  # Coll_bias0
    assert detector.bias_generation == 0
    profiles.switch(0, detector)
    assert profiles.active == 0 and detector.export_state() == learned
    profiles.switch(0, detector)  # the active profile: nothing happens
    assert detector.export_state() == learned
    assert worker.done == 0  # nothing written without persist


def test_profiles_persist_a_learning_and_the_active_profile(tmp_path: Path) -> None:
    config = in_dir(tmp_path)
    worker = IoWorker(threaded=False)
    profiles = Profiles(config, fresh_state(), worker, lambda: 1000.0, persist=True)
    counts: Counter[str] = Counter()
    detector = Detector(config.n_joints, config.detector)
    profiles.load(detector, counts, T0)
    assert profiles.active == 0 and profiles.rejected == 0 and not +counts
    assert profiles.deadline() == T0 + config.state.save_interval_s

    learned = learned_state(1)
    detector.restore_state(learned)
    profiles.maybe_save(detector, T0 + 1.0)  # a new bias generation: saved at once
    assert (tmp_path / "profile-0.json").exists()
    assert 0 in profiles.commissioning  # its first learning: the wear reference
    profiles.switch(2, detector)
    assert json.loads((tmp_path / "daemon.json").read_text())["active_profile"] == 2

    again = Profiles(config, fresh_state(), IoWorker(threaded=False), lambda: 0.0, persist=True)
    detector2 = Detector(config.n_joints, config.detector)
    again.load(detector2, Counter(), T0)
    assert again.active == 2
    assert detector2.export_state() == fresh_state()  # profile 2 never learned
    again.switch(0, detector2)
    assert detector2.export_state() == learned
    assert set(again.commissioning) == {0}


def test_profiles_save_unchanged_state_not_before_the_interval(tmp_path: Path) -> None:
    config = in_dir(tmp_path)
    worker = IoWorker(threaded=False)
    profiles = Profiles(config, fresh_state(), worker, lambda: 1.0, persist=True)
    detector = detector_with(learned_state(1))
    profiles.load(detector, Counter(), T0)
    profiles.maybe_save(detector, T0)
    written = worker.done
    assert written >= 1
    interval = config.state.save_interval_s
    profiles.maybe_save(detector, T0 + interval / 2)
    assert worker.done == written  # same generation and sensitivity, before the interval
    profiles.maybe_save(detector, T0 + interval)
    assert worker.done == written  # due, but the state did not change: nothing to write
    assert profiles.deadline() == T0 + 2 * interval


def test_profiles_save_now_writes_synchronously(tmp_path: Path) -> None:
    config = in_dir(tmp_path)
    profiles = Profiles(config, fresh_state(), IoWorker(threaded=False), lambda: 5.0, persist=True)
    detector = Detector(config.n_joints, config.detector)
    profiles.load(detector, Counter(), T0)
    detector.restore_state(learned_state(4))
    profiles.save_now(detector)
    doc = json.loads((tmp_path / "profile-0.json").read_text())
    assert doc["state"]["bias_generation"] == 4
    assert json.loads((tmp_path / "daemon.json").read_text())["active_profile"] == 0


def test_profiles_count_a_corrupt_file_and_run_that_profile_fresh(tmp_path: Path) -> None:
    config = in_dir(tmp_path)
    (tmp_path / "profile-0.json").write_text("{not json")
    profiles = Profiles(config, fresh_state(), IoWorker(threaded=False), lambda: 0.0, persist=True)
    counts: Counter[str] = Counter()
    detector = Detector(config.n_joints, config.detector)
    profiles.load(detector, counts, T0)
    assert counts["state_corrupt"] == 1 and profiles.rejected == 1
    assert detector.export_state() == fresh_state()


# --- input watch -------------------------------------------------------------------------------


class WatchRig:
    def __init__(self, foreign_tx_fault: int = CONFIG.supervision.foreign_tx_fault) -> None:
        self.codec = CONFIG.codec()
        self.pipeline = Pipeline(self.codec, CONFIG.detector, CONFIG.pairing)
        self.counts: Counter[str] = Counter()
        self.watch = InputWatch(self.pipeline, self.counts, ratelog(), foreign_tx_fault, 0.05)
        self.k = 0

    def cycle(self, now: float) -> str | None:
        self.k += 1
        for msg in self.codec.encode_cycle([0.5] * 6, [0.5] * 6, counter=self.k, t=now):
            step = self.pipeline.feed(msg, now)
            fault = self.watch.check(now, sample=step is not None)
            assert fault is None
        return None

    def conflict(self, now: float) -> str | None:
        """A different frame for the last cycle's first current frame (already used)."""
        msg = self.codec.encode_cycle([0.9] * 6, [0.5] * 6, counter=self.k, t=now)[0]
        step = self.pipeline.feed(msg, now)
        return self.watch.check(now, sample=step is not None)


def test_input_watch_silence_is_a_fault_only_after_the_input_timeout() -> None:
    timeout = 0.05  # WatchRig's input_timeout_s
    watch = WatchRig().watch
    watch.heard_at = T0
    assert watch.silence(T0 + timeout) is None
    assert watch.silence_deadline() > T0 + timeout  # the poll that finds it is not early
    detail = watch.silence(watch.silence_deadline())
    assert detail is not None and detail.startswith("no complete sample for 0.050")
    watch.heard_at = T0 + 1.0  # a counted sample: the timeout starts again
    assert watch.silence(T0 + 1.0 + timeout) is None


def test_input_watch_conflicting_frames_make_a_foreign_tx_fault_at_the_limit() -> None:
    limit = CONFIG.supervision.foreign_tx_fault
    assert limit >= 2
    rig = WatchRig()
    t = T0
    for i in range(1, limit):
        t += 0.01
        rig.cycle(t)
        assert rig.conflict(t) is None
        assert rig.counts["frame_conflicts"] == i
    t += 0.01
    rig.cycle(t)
    detail = rig.conflict(t)
    assert detail is not None
    assert detail.startswith(f"{limit} conflicting current frames within 1 s")


def test_input_watch_conflicts_further_apart_than_a_second_are_no_fault() -> None:
    rig = WatchRig()
    for i in range(3 * CONFIG.supervision.foreign_tx_fault):
        t = T0 + 0.6 * i
        rig.cycle(t)
        assert rig.conflict(t) is None
    assert rig.counts["frame_conflicts"] == 3 * CONFIG.supervision.foreign_tx_fault


def test_input_watch_without_a_limit_conflicts_are_counted_only() -> None:
    rig = WatchRig(foreign_tx_fault=0)
    for i in range(10):
        rig.cycle(T0 + 0.001 * i)
        assert rig.conflict(T0 + 0.001 * i) is None
    assert rig.counts["frame_conflicts"] == 10


@pytest.mark.parametrize("stop_first", [False, True])
def test_input_watch_a_stop_near_a_contradicted_sample_is_suspect_once(stop_first: bool) -> None:
    rig = WatchRig(foreign_tx_fault=0)
    rig.cycle(T0)
    near = T0 + SUSPECT_WINDOW_S / 2
    if stop_first:
        rig.watch.collision_stop(T0)
        rig.cycle(near)
        rig.conflict(near)  # right after its cycle (the stamp of a frame of that cycle)
    else:
        rig.conflict(T0)
        rig.watch.collision_stop(near)
    assert rig.counts["suspect_trips"] == 1
    rig.cycle(near)
    rig.conflict(near)  # more contradictions around the same stop: still one suspect stop
    assert rig.counts["suspect_trips"] == 1


def test_input_watch_a_stop_far_from_a_contradicted_sample_is_not_suspect() -> None:
    rig = WatchRig(foreign_tx_fault=0)
    rig.cycle(T0)
    rig.conflict(T0)
    rig.watch.collision_stop(T0 + 2 * SUSPECT_WINDOW_S)
    assert rig.counts["suspect_trips"] == 0


# --- mute --------------------------------------------------------------------------------------


def test_mute_runs_at_most_mute_max_s_and_within_its_budget() -> None:
    sup = CONFIG.supervision
    mute = Mute(MuteBudget(sup.mute_budget_s, sup.mute_window_s), sup.mute_max_s)
    assert mute.allowed(T0) and mute.until is None and not mute.expired(T0)
    mute.start(T0)
    length = min(sup.mute_max_s, sup.mute_budget_s)
    assert mute.until == pytest.approx(T0 + length)
    assert not mute.expired(T0 + length * 0.99)
    assert mute.expired(T0 + length)
    mute.end(T0 + length)
    assert mute.until is None and not mute.expired(T0 + 2 * length)
    if length >= sup.mute_budget_s:
        assert not mute.allowed(T0 + length)  # the budget is used up in this window
    assert mute.allowed(T0 + sup.mute_window_s + length)  # the window has moved past it


def test_mute_after_an_unmute_gets_only_what_is_left() -> None:
    mute = Mute(MuteBudget(10.0, 100.0), 8.0)
    mute.start(T0)
    mute.end(T0 + 6.0)  # UNMUTE after 6 s
    mute.start(T0 + 6.5)
    assert mute.until == pytest.approx(T0 + 6.5 + 4.0)  # 10 s budget − 6 s used


# --- the state machine -------------------------------------------------------------------------


@pytest.mark.parametrize("observe", [False, True])
@pytest.mark.parametrize("state", list(DaemonState), ids=lambda s: s.name)
def test_transition_is_rule_for_every_state_input_and_mode(
    state: DaemonState, observe: bool
) -> None:
    for event in Input:
        assert transition(state, event, observe=observe) == rule(state, event, observe=observe)


def _daemon_in(tmp_path: Path, observe: bool) -> tuple[Daemon, list[can.Message]]:
    config = dataclasses.replace(
        CONFIG,
        robot=dataclasses.replace(CONFIG.robot, mode=Mode.OBSERVE if observe else Mode.PROTECT),
        state=dataclasses.replace(CONFIG.state, dir=tmp_path / "state"),
        events=dataclasses.replace(CONFIG.events, dir=tmp_path / "events"),
    )
    sent: list[can.Message] = []
    daemon = Daemon(config, sent.append, persist=False)
    daemon.bus.opened(T0)
    return daemon, sent


def _events(daemon: Daemon) -> int:
    return sum(n for kind, n in daemon.counts.items() if kind.startswith("event_"))


_REASON = {Input.TRIP: StopReason.COLLISION, Input.FAULT: StopReason.FAULT_INTERNAL}


@pytest.mark.parametrize("observe", [False, True])
@pytest.mark.parametrize("state", list(DaemonState), ids=lambda s: s.name)
def test_machine_carries_out_every_action_of_every_transition(
    tmp_path: Path, state: DaemonState, observe: bool
) -> None:
    """Each (state, input): the machine ends in the table's state and does what each of the
    table's actions says, on the real parts, and nothing the table does not say."""
    for i, event in enumerate(Input):
        daemon, sent = _daemon_in(tmp_path / f"{i}", observe)
        machine = daemon.machine
        machine.state = state
        machine.armed = True
        if state is DaemonState.MUTED:
            daemon.mute.start(T0 - 1.0)
        daemon.stops.last_reason = StopReason.FAULT_BUS
        events_before = _events(daemon)
        tr = transition(state, event, observe=observe)
        got = machine.apply(event, T0, reason=_REASON.get(event), argument=2)
        assert got == tr and machine.state is tr.state, (state, event)
        stop_id = daemon.protocol.stop.frame_id
        stops = [m for m in sent if m.arbitration_id == stop_id]
        expect_stop = Action.SEND_STOP in tr.actions and not observe
        assert len(stops) == (1 if expect_stop else 0), (state, event)
        if Action.SEND_STOP in tr.actions:
            assert daemon.stops.last_reason is _REASON[event]
        elif Action.CLEAR_STOP in tr.actions:
            assert daemon.stops.last_reason is None
        else:
            assert daemon.stops.last_reason is StopReason.FAULT_BUS
        muted = daemon.mute.until is not None
        if Action.START_MUTE in tr.actions:
            assert muted
        elif Action.END_MUTE in tr.actions:
            assert not muted
        else:
            assert muted is (state is DaemonState.MUTED)
        assert (daemon.profiles.active == 2) is (Action.APPLY_PROFILE in tr.actions)
        assert _events(daemon) - events_before == (1 if Action.RECORD in tr.actions else 0)
        daemon.worker.close()


# --- no thread unasked -----------------------------------------------------------------------


def test_a_daemon_starts_no_thread_until_it_has_a_file_to_write(tmp_path: Path) -> None:
    import threading

    config = dataclasses.replace(
        CONFIG,
        state=dataclasses.replace(CONFIG.state, dir=tmp_path / "state"),
        events=dataclasses.replace(CONFIG.events, dir=tmp_path / "events"),
    )
    def io_threads() -> set[int | None]:
        return {t.ident for t in threading.enumerate() if t.name == "vcs-edge-io"}

    before = io_threads()  # other tests' writers may still be ending: only new ones count
    daemon = Daemon(config, lambda msg: None)
    assert not io_threads() - before  # constructing it starts nothing
    done = threading.Event()
    daemon.worker.submit(done.set)  # the first job starts the writer thread
    assert done.wait(5.0)
    started = io_threads() - before
    assert len(started) == 1
    daemon.worker.close()
    assert not io_threads() & started
