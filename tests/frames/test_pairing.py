"""Pairing frames into one sample per control cycle, under missing, late, duplicate and
reordered frames, counter wraparound, counter jumps (stray frames, lost stretches, restarted
senders) and time-window mode."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import can
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from vcs_edge.errors import ConfigError
from vcs_edge.frames import (
    Codec,
    CodecSpec,
    FramePart,
    FrameRejected,
    PairedSample,
    Pairer,
    PairingConfig,
    RejectReason,
    SignalRef,
    default_spec,
    load_database,
)

from .conftest import DBC_HEAD, DEFAULT_DBC, dbc_from_text

PERIOD = 0.001
SPACING = 50e-6  # frames of one cycle 50 us apart


@lru_cache(maxsize=4)
def codec(n_joints: int = 6, with_counter: bool = True) -> Codec:
    spec = default_spec(n_joints)
    if not with_counter:
        spec = dataclasses.replace(spec, cycle_counters=())
    return Codec(load_database(DEFAULT_DBC), spec)


def truth(k: int, n: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Values that differ from cycle to cycle and joint to joint (multiples of 5 mA)."""
    measured = tuple(((k * 37 + j * 11) % 8000 - 4000) * 0.005 for j in range(n))
    feedforward = tuple(((k * 53 + j * 17) % 8000 - 4000) * 0.005 for j in range(n))
    return measured, feedforward


@lru_cache(maxsize=4096)
def parts_of(k: int, n_joints: int = 6, with_counter: bool = True) -> tuple[FramePart, ...]:
    c = codec(n_joints, with_counter)
    measured, feedforward = truth(k, n_joints)
    frames = c.encode_cycle(
        measured, feedforward, counter=k, armed=k % 3 != 0, cycle_start=k % 10 == 0
    )
    out = []
    for i, frame in enumerate(frames):
        frame.timestamp = k * PERIOD + i * SPACING
        out.append(c.decode(frame))
    return tuple(out)


def at(part: FramePart, t: float) -> FramePart:
    return dataclasses.replace(part, t=t)


def run(pairer: Pairer, parts: list[FramePart]) -> list[PairedSample]:
    return [s for p in parts if (s := pairer.push(p)) is not None]


def assert_is_cycle(sample: PairedSample, k: int, n: int = 6) -> None:
    measured, feedforward = truth(k, n)
    assert sample.counter == k % 64
    assert sample.measured == pytest.approx(measured, abs=1e-9)
    assert sample.feedforward == pytest.approx(feedforward, abs=1e-9)
    assert sample.armed == (k % 3 != 0)
    assert sample.cycle_start == (k % 10 == 0)


def stream(cycles: range, n: int = 6) -> list[FramePart]:
    return [p for k in cycles for p in parts_of(k, n)]


# --- counter mode ----------------------------------------------------------------------------


def test_clean_stream_gives_one_sample_per_cycle() -> None:
    pairer = Pairer(codec().layout)
    samples = run(pairer, stream(range(10)))
    assert len(samples) == 10
    for k, s in enumerate(samples):
        assert_is_cycle(s, k)
        assert s.t == parts_of(k)[-1].t  # time of the frame that completed the cycle
        assert s.gap == 0
    st_ = pairer.stats()
    assert (st_.samples, st_.incomplete, st_.missed, st_.duplicate, st_.late) == (10, 0, 0, 0, 0)


def test_missing_frame_drops_the_cycle() -> None:
    pairer = Pairer(codec().layout)
    parts = [p for p in stream(range(6)) if not (p.counter == 3 and p.slot == 2)]
    samples = run(pairer, parts)
    assert [s.counter for s in samples] == [0, 1, 2, 4, 5]
    assert samples[3].gap == 1
    assert pairer.stats().incomplete == 1
    assert pairer.consecutive_incomplete == 0


def test_a_repeated_frame_is_a_duplicate_and_the_cycle_is_kept() -> None:
    pairer = Pairer(codec().layout)
    parts = [*parts_of(2)[:2], parts_of(2)[1], *parts_of(2)[2:]]
    samples = run(pairer, parts)
    assert len(samples) == 1
    assert_is_cycle(samples[0], 2)
    assert pairer.stats().duplicate == 1 and pairer.conflicts == 0


@pytest.mark.parametrize("first", ["impostor", "genuine"])
def test_a_different_second_frame_is_a_conflict_and_drops_the_cycle(first) -> None:
    """A second transmitter on an ID: two different frames for one slot and cycle. Nobody
    can tell which is genuine, whichever came first: the cycle is dropped (incomplete), the
    conflict counted per CAN ID; the next cycle pairs as usual."""
    layout = codec().layout
    pairer = Pairer(layout)
    genuine = parts_of(2)[1]
    impostor = dataclasses.replace(genuine, measured=(9.0, 9.0))
    pair = [impostor, genuine] if first == "impostor" else [genuine, impostor]
    parts = [*stream(range(2)), parts_of(2)[0], *pair, *parts_of(2)[2:], *parts_of(3)]
    samples = run(pairer, parts)
    assert [s.counter for s in samples] == [0, 1, 3]
    assert samples[2].gap == 1
    assert pairer.conflicts == 1
    assert pairer.conflicts_by_id == {layout.slots[1].frame_id: 1}
    assert pairer.stats().incomplete == 1
    assert "VCS_MeasCurrent2" in pairer.last_conflict


def test_an_armed_zero_frame_sent_before_the_genuine_one_does_not_disarm() -> None:
    """The spoof of issue 15: Armed = 0 on the feedforward frame, just before the genuine."""
    spec = codec().spec
    pairer = Pairer(codec().layout)
    slot = next(s.index for s in codec().layout.slots if s.has_armed)
    k = 4  # armed (k % 3 != 0)
    genuine = parts_of(k)[slot]
    spoof = dataclasses.replace(genuine, armed=False)
    frames = list(parts_of(k))
    frames.insert(slot, spoof)
    samples = run(pairer, [*stream(range(k)), *frames])
    assert [s.counter for s in samples] == list(range(k))  # cycle k dropped, not unarmed
    assert pairer.conflicts == 1 and spec.armed is not None


def test_a_different_frame_after_its_cycle_was_used_is_a_conflict() -> None:
    """The impostor's frame completed the cycle (the sample left with it); the genuine one
    arrives late: counted as a conflict (the daemon acts on the count)."""
    pairer = Pairer(codec().layout)
    last = parts_of(2)[-1]
    impostor = dataclasses.replace(last, feedforward=(1.0, 1.0))
    samples = run(pairer, [*stream(range(2)), *parts_of(2)[:-1], impostor, last, *parts_of(3)])
    assert [s.counter for s in samples] == [0, 1, 2, 3]
    assert pairer.conflicts == 1 and pairer.stats().late == 1
    # a late repeat of the frame used is no conflict
    pairer2 = Pairer(codec().layout)
    run(pairer2, [*stream(range(3)), parts_of(2)[-1], *parts_of(3)])
    assert pairer2.conflicts == 0


def test_late_frame_of_an_emitted_cycle_is_ignored() -> None:
    pairer = Pairer(codec().layout)
    parts = [*stream(range(3)), at(parts_of(1)[0], 0.0031), *parts_of(3)]
    samples = run(pairer, parts)
    assert [s.counter for s in samples] == [0, 1, 2, 3]
    assert pairer.stats().late == 1


def test_frame_overtaking_into_the_next_cycle_is_still_paired() -> None:
    # Last frame of cycle 4 arrives after the first frame of cycle 5: both cycles are kept.
    c4, c5 = parts_of(4), parts_of(5)
    parts = [*c4[:-1], c5[0], at(c4[-1], c5[0].t + 1e-5), *c5[1:]]
    pairer = Pairer(codec().layout)
    samples = run(pairer, parts)
    assert [s.counter for s in samples] == [4, 5]
    assert_is_cycle(samples[0], 4)
    assert pairer.stats().reordered == 1
    assert pairer.stats().incomplete == 0


def test_more_open_cycles_than_allowed_drops_the_oldest() -> None:
    c4, c5, c6 = parts_of(4), parts_of(5), parts_of(6)
    parts = [*c4[:-1], c5[0], c6[0], at(c4[-1], c6[0].t + 1e-5), *c5[1:], *c6[1:]]
    pairer = Pairer(codec().layout, PairingConfig(max_open=2))
    samples = run(pairer, parts)
    assert [s.counter for s in samples] == [5, 6]
    stats = pairer.stats()
    assert (stats.incomplete, stats.late) == (1, 1)


def test_completed_cycle_drops_older_open_cycles_so_samples_stay_in_order() -> None:
    c4, c5 = parts_of(4), parts_of(5)
    parts = [*c4[:-1], *c5, at(c4[-1], c5[-1].t + 1e-5)]
    pairer = Pairer(codec().layout)
    samples = run(pairer, parts)
    assert [s.counter for s in samples] == [5]
    assert samples[0].gap == 1
    assert pairer.stats().late == 1


def test_counter_wraps_around() -> None:
    pairer = Pairer(codec().layout)
    samples = run(pairer, stream(range(58, 75)))
    assert [s.counter for s in samples] == [k % 64 for k in range(58, 75)]
    for k, s in zip(range(58, 75), samples, strict=True):
        assert_is_cycle(s, k)
    assert pairer.stats().late == 0


def test_whole_missing_cycles_are_counted_and_make_a_fault() -> None:
    pairer = Pairer(codec().layout, PairingConfig(fault_after=3))
    run(pairer, stream(range(0, 2)))
    samples = run(pairer, stream(range(5, 6)))  # cycles 2, 3, 4 never seen
    assert samples[0].gap == 3
    assert pairer.stats().missed == 3
    assert not pairer.fault  # the sample ended the run


def test_consecutive_incomplete_cycles_raise_the_fault_flag() -> None:
    pairer = Pairer(codec().layout, PairingConfig(fault_after=3))
    run(pairer, stream(range(2)))
    runs = []
    for k in range(2, 7):
        run(pairer, list(parts_of(k)[:-1]))  # always the last frame missing
        runs.append(pairer.consecutive_incomplete)
    # Cycle k is dropped once cycle k+2 opens (max_open=2): the run lags by up to two cycles.
    assert runs == [0, 0, 1, 2, 3]
    assert pairer.fault
    samples = run(pairer, list(parts_of(7)))
    assert samples[0].gap == 5  # cycles 2..6: dropped when 7 completed
    assert pairer.consecutive_incomplete == 0 and not pairer.fault


def test_stale_open_cycle_is_dropped_by_age() -> None:
    c4, c5 = parts_of(4), parts_of(5)
    late_c5 = [at(p, p.t + 0.008) for p in c5]
    late_missing = at(c4[-1], late_c5[0].t + 1e-5)
    parts = [*c4[:-1], late_c5[0], late_missing, *late_c5[1:]]
    strict = Pairer(codec().layout, PairingConfig(max_age_s=0.005))
    assert [s.counter for s in run(strict, parts)] == [5]
    assert strict.stats().late == 1
    lenient = Pairer(codec().layout, PairingConfig(max_age_s=1.0))
    assert [s.counter for s in run(lenient, parts)] == [4, 5]


def test_silence_resyncs_the_counter() -> None:
    pairer = Pairer(codec().layout, PairingConfig(resync_gap_s=0.02))
    run(pairer, stream(range(10, 12)))
    # Sender restarts: counter 3 is "behind" 11, but comes after a 50 ms silence.
    restarted = [at(p, p.t + 0.05) for p in stream(range(3, 5))]
    samples = run(pairer, restarted)
    assert [s.counter for s in samples] == [3, 4]
    assert pairer.stats().resyncs == 1
    assert pairer.stats().late == 0


def test_without_silence_a_counter_far_behind_is_a_new_phase_once_confirmed() -> None:
    # Before the jump rule this counter (8 behind) was "late" until the stream caught up.
    pairer = Pairer(codec().layout)
    run(pairer, stream(range(10, 12)))
    backwards = [at(p, 0.012 + i * SPACING) for i, p in enumerate(parts_of(3))]
    samples = run(pairer, backwards)
    assert [s.counter for s in samples] == [3]
    assert_is_cycle(samples[0], 3)
    stats = pairer.stats()
    assert (stats.late, stats.resyncs, stats.missed, stats.counter_jumps) == (0, 1, 0, 0)


def test_flush_drops_open_cycles() -> None:
    pairer = Pairer(codec().layout)
    run(pairer, list(parts_of(0)[:2]))
    pairer.flush()
    assert pairer.stats().incomplete == 1
    assert pairer.consecutive_incomplete == 1


@settings(deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(st.permutations(range(4)), st.integers(0, 200))
def test_any_order_within_a_cycle_gives_the_same_sample(order: list[int], k: int) -> None:
    parts = parts_of(k)
    reference = run(Pairer(codec().layout), list(parts))
    shuffled = run(Pairer(codec().layout), [parts[i] for i in order])
    assert len(reference) == len(shuffled) == 1
    assert dataclasses.replace(shuffled[0], t=0.0) == dataclasses.replace(reference[0], t=0.0)
    assert shuffled[0].t == parts[order[-1]].t


@settings(deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(st.permutations(range(8)))
def test_any_order_within_a_twelve_joint_cycle(order: list[int]) -> None:
    parts = parts_of(7, 12)
    samples = run(Pairer(codec(12).layout), [parts[i] for i in order])
    assert len(samples) == 1
    assert_is_cycle(samples[0], 7, 12)


faults = st.lists(
    st.sampled_from(["ok", "ok", "ok", "drop", "dup", "swap"]), min_size=40, max_size=40
)


@settings(max_examples=200, deadline=None)
@given(faults, st.integers(0, 63))
# Found by a CI run against the pairer before the counter-jump rule: 5 frames dropped at the end.
@example(["ok"] * 32 + ["drop"] * 5 + ["ok"] * 3, 0)
# A jump before any cycle has closed is a new counter phase (a resync, docs/protocol.md rule 8):
# the skipped cycle is not counted as missed.
@example(["ok", "ok", "ok", "drop"] * 2 + ["drop"] * 4 + ["ok"] * 28, 0)
def test_no_sample_ever_lacks_a_joint_or_mixes_cycles(actions: list[str], start: int) -> None:
    cycles = range(start, start + 10)  # 10 cycles x 4 frames = 40 frames, one action each
    parts = list(stream(cycles))
    out: list[FramePart] = []
    i = 0
    while i < len(parts):
        action = actions[i]
        if action == "drop":
            pass
        elif action == "dup":
            out += [parts[i], parts[i]]
        elif action == "swap" and i + 1 < len(parts):
            out += [parts[i + 1], parts[i]]
            i += 1
        else:
            out.append(parts[i])
        i += 1
    pairer = Pairer(codec().layout)
    samples = run(pairer, out)
    for s in samples:
        assert not any(math.isnan(v) for v in s.measured + s.feedforward)
        k = next(k for k in cycles if k % 64 == s.counter)
        assert_is_cycle(s, k)
    order = [next(k for k in cycles if k % 64 == s.counter) for s in samples]
    assert order == sorted(set(order))  # in cycle order, each at most once
    # Every cycle whose frames all arrived without crossing into another cycle is emitted.
    delivered: dict[int, set[int]] = {}
    for p in out:
        delivered.setdefault(p.counter, set()).add(p.slot)  # type: ignore[arg-type]
    clean = [
        k for k in cycles if delivered.get(k % 64) == {0, 1, 2, 3} and not _crossed(out, k % 64)
    ]
    assert set(clean) <= set(order)
    # Accounting: every cycle from the one of the first frame to the last one seen is emitted,
    # dropped or missed; frames of cycles before the first frame's cycle count as late.
    pairer.flush()
    stats = pairer.stats()
    if out:
        cycle_of = {k % 64: k for k in cycles}
        ks = [cycle_of[p.counter] for p in out if p.counter is not None]
        first, last = ks[0], max(ks)
        accounted = stats.samples + stats.incomplete + stats.missed
        assert accounted <= last - first + 1
        if stats.resyncs == 0:
            # A counter jump in the very last frames is held and, never confirmed, dropped by
            # flush. (A resync skips cycles without counting them: a restarted sender.)
            assert last - first + 1 - stats.counter_jumps <= accounted
        assert stats.late >= len([k for k in ks if k < first])


def _crossed(parts: list[FramePart], counter: int) -> bool:
    idx = [i for i, p in enumerate(parts) if p.counter == counter]
    return any(parts[i].counter != counter for i in range(idx[0], idx[-1] + 1))


# --- counter jumps: stray frames, lost stretches, restarted senders --------------------------


def stray(slot: int, payload: bytes, t: float, *, with_counter: bool = True) -> FramePart | None:
    """What the codec makes of an arbitrary payload on the ID of ``slot`` (None: rejected),
    sealed with a valid E2E CRC: the worst case, a stray frame that passes the CRC check."""
    c = codec(6, with_counter)
    fid = c.layout.slots[slot].frame_id
    data = bytearray(payload)
    if len(data) == 8:
        c.seal(fid, data)
    frame = can.Message(arbitration_id=fid, is_extended_id=False, data=data, timestamp=t)
    try:
        return c.decode(frame)
    except FrameRejected:
        return None


def overtaking(parts: list[FramePart]) -> list[FramePart]:
    """The last frame of every cycle overtaken by the first frame of the next one."""
    out = list(parts)
    for i in range(3, len(out) - 1, 4):
        a, b = out[i], out[i + 1]
        out[i], out[i + 1] = at(b, a.t), at(a, b.t)
    return out


def restarted(cycles: range, t0: float) -> list[FramePart]:
    """The frames of ``cycles`` sent from ``t0`` on, one period apart (a sender's new phase)."""
    first = cycles[0]
    return [at(p, p.t - first * PERIOD + t0) for k in cycles for p in parts_of(k)]


def test_stray_frame_with_a_far_counter_is_dropped_and_costs_nothing() -> None:
    # The daemon engineer's case: ff x 8 on 0x100 decodes (all currents -0.005 A) with counter
    # 63; 27 cycles ahead of the stream, it used to count 26 missed cycles and then make the
    # genuine frames late for 32 cycles (input-loss FAULT in the daemon).
    parts = stream(range(30, 50))
    where = 4 * 7 + 2  # in the middle of cycle 37
    garbage = stray(0, b"\xff" * 8, parts[where - 1].t + 1e-5)
    assert garbage is not None and garbage.counter == 63
    pairer = Pairer(codec().layout)
    runs = []
    samples = []
    for p in [*parts[:where], garbage, *parts[where:]]:
        if (s := pairer.push(p)) is not None:
            samples.append(s)
        runs.append(pairer.consecutive_incomplete)
    assert [s.counter for s in samples] == list(range(30, 50))
    for k, s in zip(range(30, 50), samples, strict=True):
        assert_is_cycle(s, k)
        assert s.gap == 0
    assert max(runs) == 0
    stats = pairer.stats()
    assert (stats.counter_jumps, stats.missed, stats.late, stats.incomplete) == (1, 0, 0, 0)
    reject = pairer.last_reject
    assert reject is not None
    assert (reject.reason, reject.frame_id) == (RejectReason.COUNTER_JUMP, 0x100)


def test_stray_frame_repeated_does_not_confirm_itself() -> None:
    parts = stream(range(30, 40))
    garbage = stray(0, b"\xff" * 8, parts[9].t + 1e-5)
    assert garbage is not None
    twice = [garbage, at(garbage, garbage.t + 1e-6)]
    pairer = Pairer(codec().layout)
    samples = run(pairer, [*parts[:10], *twice, *parts[10:]])
    assert [s.counter for s in samples] == list(range(30, 40))
    stats = pairer.stats()
    assert (stats.counter_jumps, stats.duplicate, stats.resyncs, stats.missed) == (1, 1, 0, 0)


def test_unrelated_jumps_replace_each_other_and_are_all_dropped() -> None:
    parts = stream(range(30, 40))
    t = parts[9].t
    a = dataclasses.replace(parts_of(0)[1], counter=50, t=t + 1e-5)
    b = dataclasses.replace(parts_of(0)[2], counter=10, t=t + 2e-5)  # no confirmation of a
    pairer = Pairer(codec().layout)
    samples = run(pairer, [*parts[:10], a, b, *parts[10:]])
    assert [s.counter for s in samples] == list(range(30, 40))
    assert pairer.stats().counter_jumps == 2


def test_late_frame_after_a_stray_frame_drops_the_stray_frame() -> None:
    parts = stream(range(30, 40))
    a = dataclasses.replace(parts_of(0)[1], counter=50, t=parts[11].t + 1e-5)
    late = at(parts_of(31)[0], a.t + 1e-5)  # cycle 31 was emitted already
    pairer = Pairer(codec().layout)
    samples = run(pairer, [*parts[:12], a, late, *parts[12:]])
    assert [s.counter for s in samples] == list(range(30, 40))
    stats = pairer.stats()
    assert (stats.counter_jumps, stats.late) == (1, 1)


def test_stray_first_frame_cannot_anchor_the_stream() -> None:
    # The daemon joins mid-stream and the first frame it sees is a stray one, far off: the
    # genuine frames are then the jump, confirmed at once, and a resync (not 27 missed cycles).
    parts = stream(range(30, 40))
    garbage = stray(0, b"\xff" * 8, parts[0].t - 1e-4)
    assert garbage is not None
    pairer = Pairer(codec().layout, PairingConfig(fault_after=2))
    samples = []
    for p in [garbage, *parts]:
        if (s := pairer.push(p)) is not None:
            samples.append(s)
        assert not pairer.fault
    assert [s.counter for s in samples] == list(range(30, 40))
    assert samples[0].gap == 1  # the stray frame's cycle, dropped as incomplete
    stats = pairer.stats()
    assert (stats.resyncs, stats.missed, stats.incomplete, stats.late) == (1, 0, 1, 0)


def test_one_lost_cycle_is_counted_at_once() -> None:
    pairer = Pairer(codec().layout)
    samples = run(pairer, [*stream(range(0, 5)), *stream(range(6, 9))])  # cycle 5 lost
    assert [s.counter for s in samples] == [0, 1, 2, 3, 4, 6, 7, 8]
    assert samples[5].gap == 1
    stats = pairer.stats()
    assert (stats.missed, stats.counter_jumps, stats.resyncs) == (1, 0, 0)


def test_a_lost_stretch_is_counted_once_the_next_frame_confirms_it() -> None:
    # Cycles 10..24 lost (15 ms, below resync_gap_s): a genuine gap, counted as missed cycles
    # and a fault; no frame of the cycle after the gap is lost.
    pairer = Pairer(codec().layout, PairingConfig(fault_after=5))
    run(pairer, stream(range(0, 10)))
    after = list(stream(range(25, 28)))
    assert pairer.push(after[0]) is None
    assert pairer.consecutive_incomplete == 0 and not pairer.fault  # held, nothing counted yet
    assert pairer.push(after[1]) is None
    assert pairer.stats().missed == 15
    assert pairer.consecutive_incomplete == 15 and pairer.fault  # the daemon's input-loss FAULT
    samples = run(pairer, after[2:])
    assert [s.counter for s in samples] == [25, 26, 27]
    assert_is_cycle(samples[0], 25)  # the held frame was paired too
    assert samples[0].gap == 15
    stats = pairer.stats()
    assert (stats.counter_jumps, stats.resyncs, stats.incomplete) == (0, 0, 0)
    assert not pairer.fault


def test_a_lost_stretch_with_an_open_cycle_drops_it() -> None:
    pairer = Pairer(codec().layout)
    run(pairer, [*stream(range(0, 5)), *parts_of(5)[:2]])  # cycle 5 half-received
    samples = run(pairer, stream(range(9, 11)))  # 6, 7, 8 lost
    assert [s.counter for s in samples] == [9, 10]
    assert samples[0].gap == 4
    stats = pairer.stats()
    assert (stats.incomplete, stats.missed) == (1, 3)


def test_a_lost_stretch_across_the_counter_wrap() -> None:
    pairer = Pairer(codec().layout)
    samples = run(pairer, [*stream(range(58, 63)), *stream(range(67, 70))])  # 63, 0, 1, 2, 3
    assert [s.counter for s in samples] == [58, 59, 60, 61, 62, 3, 4, 5]
    assert samples[5].gap == 4
    assert_is_cycle(samples[5], 67)
    stats = pairer.stats()
    assert (stats.missed, stats.late, stats.counter_jumps) == (4, 0, 0)


def test_a_stray_frame_across_the_counter_wrap() -> None:
    parts = stream(range(60, 70))  # counters 60..63, 0..5
    garbage = dataclasses.replace(parts_of(0)[3], counter=30, t=parts[15].t + 1e-5)
    pairer = Pairer(codec().layout, PairingConfig(fault_after=1))
    samples = []
    for p in [*parts[:16], garbage, *parts[16:]]:
        if (s := pairer.push(p)) is not None:
            samples.append(s)
        assert not pairer.fault
    assert [s.counter for s in samples] == [k % 64 for k in range(60, 70)]
    assert pairer.stats().counter_jumps == 1


@pytest.mark.parametrize(("old", "new"), [(range(30, 41), 20), (range(58, 66), 40)])
def test_controller_restart_with_a_new_counter_phase_resyncs_after_confirmation(
    old: range, new: int
) -> None:
    # The sender restarts its counter behind the stream (by more than M/2 ahead) without a
    # silence of resync_gap_s: 20 after 40; and across the wrap, 40 after 58..63, 0, 1.
    pairer = Pairer(codec().layout, PairingConfig(fault_after=1))
    before = run(pairer, stream(old))
    assert [s.counter for s in before] == [k % 64 for k in old]
    fresh = restarted(range(new, new + 5), parts_of(old[-1])[-1].t + PERIOD)
    samples = []
    for p in fresh:
        if (s := pairer.push(p)) is not None:
            samples.append(s)
        assert not pairer.fault
    assert [s.counter for s in samples] == list(range(new, new + 5))  # nothing lost
    for k, s in zip(range(new, new + 5), samples, strict=True):
        assert s.measured == pytest.approx(truth(k, 6)[0], abs=1e-9)
        assert s.gap == 0
    stats = pairer.stats()
    assert (stats.resyncs, stats.missed, stats.late, stats.incomplete) == (1, 0, 0, 0)
    assert stats.counter_jumps == 0


def test_controller_restart_in_the_middle_of_a_cycle_drops_only_that_cycle() -> None:
    pairer = Pairer(codec().layout)
    run(pairer, [*stream(range(30, 40)), *parts_of(40)[:2]])
    fresh = restarted(range(20, 23), parts_of(40)[1].t + PERIOD)
    samples = run(pairer, fresh)
    assert [s.counter for s in samples] == [20, 21, 22]
    assert samples[0].gap == 1  # the half cycle 40
    stats = pairer.stats()
    assert (stats.resyncs, stats.incomplete, stats.missed) == (1, 1, 0)


def test_a_new_phase_ahead_reads_as_lost_cycles() -> None:
    # Without a silence, a counter up to M/2 ahead cannot be told from lost cycles; it is counted
    # as lost (the fail-safe reading). A restarted sender is silent for longer than
    # resync_gap_s anyway, and that resyncs without counting.
    pairer = Pairer(codec().layout)
    run(pairer, stream(range(30, 41)))
    samples = run(pairer, restarted(range(60, 63), parts_of(40)[-1].t + PERIOD))
    assert [s.counter for s in samples] == [60, 61, 62]
    assert samples[0].gap == 19
    assert pairer.stats().missed == 19
    pairer = Pairer(codec().layout)
    run(pairer, stream(range(30, 41)))
    silent = restarted(range(60, 63), parts_of(40)[-1].t + 0.05)
    assert [s.gap for s in run(pairer, silent)] == [0, 0, 0]
    assert pairer.stats().resyncs == 1


def test_a_held_frame_is_dropped_by_flush_and_by_silence() -> None:
    pairer = Pairer(codec().layout)
    run(pairer, stream(range(30, 35)))
    pairer.push(dataclasses.replace(parts_of(0)[0], counter=60, t=0.0351))
    pairer.flush()
    assert pairer.stats().counter_jumps == 1
    run(pairer, stream(range(40, 45)))
    pairer.push(dataclasses.replace(parts_of(0)[0], counter=10, t=0.0451))
    after_silence = [at(p, p.t + 0.03) for p in parts_of(45)]
    assert [s.counter for s in run(pairer, after_silence)] == [45]
    stats = pairer.stats()
    assert (stats.counter_jumps, stats.resyncs) == (2, 1)


def test_max_jump_widens_what_is_taken_at_once() -> None:
    gap = [*stream(range(0, 5)), *stream(range(8, 10))]  # 5, 6, 7 lost
    wide = Pairer(codec().layout, PairingConfig(max_jump=4))
    assert [s.gap for s in run(wide, gap)] == [0, 0, 0, 0, 0, 3, 0]
    assert wide.stats().missed == 3
    # max_jump >= M/2 - 1 is the rule before tentative frames: one stray frame far ahead is
    # taken at once and, when its cycle ages out, counted as 26 missed cycles (a fault), and
    # the genuine frames after it are late.
    parts = stream(range(30, 50))
    garbage = dataclasses.replace(parts_of(0)[0], counter=63, t=parts[27].t + 1e-5)
    legacy = Pairer(codec().layout, PairingConfig(max_jump=31))
    faults = []
    samples = []
    for p in [*parts[:28], garbage, *parts[28:]]:
        if (s := legacy.push(p)) is not None:
            samples.append(s)
        faults.append(legacy.fault)
    assert any(faults) and len(samples) < 20
    assert legacy.stats().late > 0 and legacy.stats().counter_jumps == 0


ONE_FRAME_DBC = DBC_HEAD + """BO_ 512 Combined: 8 RC
 SG_ I_J1 : 0|14@1- (0.005,0) [-40.955|40.955] "A" VCS
 SG_ Iff_J1 : 14|14@1- (0.005,0) [-40.955|40.955] "A" VCS
 SG_ CycleCounter : 56|6@1+ (1,0) [0|63] "" VCS
"""


def test_one_frame_cycle_jump() -> None:
    spec = CodecSpec(
        measured=(SignalRef("Combined", "I_J1"),),
        feedforward=(SignalRef("Combined", "Iff_J1"),),
        cycle_counters=(SignalRef("Combined", "CycleCounter"),),
    )
    one = Codec(dbc_from_text(ONE_FRAME_DBC), spec)
    assert len(one.layout.slots) == 1

    def frames(ks: list[int]) -> list[FramePart]:
        return [
            one.decode(one.encode_cycle([0.1 * k], [0.0], counter=k, t=i * PERIOD)[0])
            for i, k in enumerate(ks)
        ]

    pairer = Pairer(one.layout)
    # 0..4, stray 40, 5..6, restart at 50 (behind): 50 is held and, confirmed by 51, counted
    # incomplete (a held frame is a whole cycle here, and push returns one sample at most);
    # then cycle 53 lost: 54 is held, confirmed by 55, and counted incomplete too.
    samples = run(pairer, frames([0, 1, 2, 3, 4, 40, 5, 6, 50, 51, 52, 54, 55, 56]))
    assert [s.counter for s in samples] == [0, 1, 2, 3, 4, 5, 6, 51, 52, 55, 56]
    assert [s.gap for s in samples[-4:]] == [1, 0, 2, 0]
    stats = pairer.stats()
    assert (stats.counter_jumps, stats.resyncs, stats.incomplete, stats.missed) == (1, 1, 2, 1)
    # Where single lost cycles are common, max_jump=2 takes them at once in such a layout.
    wide = Pairer(one.layout, PairingConfig(max_jump=2))
    samples = run(wide, frames([0, 1, 2, 4, 5]))
    assert [s.counter for s in samples] == [0, 1, 2, 4, 5]


@pytest.mark.parametrize("overtake", [False, True])
def test_one_frame_with_any_counter_on_any_slot_anywhere_costs_at_most_one_cycle(
    overtake: bool,
) -> None:
    """Exhaustive over counter (0..63), slot and position, across the counter wrap. At most
    two cycles: a stray frame that contradicts a genuine one drops that cycle (a conflict,
    nobody can tell which is genuine), and as the very first frame it also sets the counter
    reference one cycle late, or at a cycle boundary with overtaking it also closes one."""
    cycles = range(61, 67)
    base = list(stream(cycles))
    if overtake:
        base = overtaking(base)
    template = parts_of(0)
    worst_loss = worst_run = 0
    for where in range(len(base) + 1):
        t = base[where - 1].t + 1e-5 if where else base[0].t - 1e-5
        for slot in range(4):
            for counter in range(64):
                part = dataclasses.replace(template[slot], counter=counter, t=t)
                pairer = Pairer(codec().layout)
                n = 0
                for p in [*base[:where], part, *base[where:]]:
                    n += pairer.push(p) is not None
                    worst_run = max(worst_run, pairer.consecutive_incomplete)
                worst_loss = max(worst_loss, len(cycles) - n)
    assert worst_loss <= 2 and worst_run <= 1


@settings(max_examples=300, deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(
    payload=st.binary(min_size=8, max_size=8),
    slot=st.integers(0, 3),
    start=st.integers(0, 63),
    where=st.integers(0, 48),
    overtake=st.booleans(),
)
def test_one_injected_frame_costs_at_most_one_cycle_and_never_a_fault(
    payload: bytes, slot: int, start: int, where: int, overtake: bool
) -> None:
    """Any single frame (random payload on a current-frame ID, anywhere in the stream, the
    stream in order or with cycles overtaking each other) costs at most two samples, the run
    of incomplete cycles never reaches 2 (so no fault for any fault_after >= 2), and a sample
    it polluted never goes unnoticed (a conflict is counted)."""
    cycles = range(start, start + 12)
    base = list(stream(cycles))
    if overtake:
        base = overtaking(base)
    reference = run(Pairer(codec().layout), base)
    assert len(reference) == len(cycles)
    t = base[where - 1].t + 1e-5 if where else base[0].t - 1e-5
    part = stray(slot, payload, t)
    assume(part is not None)  # a payload the codec refuses never reaches the pairer
    assert part is not None
    pairer = Pairer(codec().layout, PairingConfig(fault_after=2))
    samples = []
    for p in [*base[:where], part, *base[where:]]:
        if (s := pairer.push(p)) is not None:
            samples.append(s)
        assert not pairer.fault
        assert pairer.consecutive_incomplete <= 1
    assert len(samples) >= len(cycles) - 2
    cycle_of = {k % 64: k for k in cycles}
    order = [cycle_of[s.counter] for s in samples if s.counter is not None]
    assert order == sorted(set(order))  # in cycle order, each at most once
    # Only a cycle that took the stray frame (same counter, first of its slot) may differ.
    polluted = [s for s, k in zip(samples, order, strict=True) if s.measured != truth_of(k)]
    assert len(polluted) <= 1
    assert all(s.counter == part.counter for s in polluted)
    assert not polluted or pairer.conflicts == 1


def truth_of(k: int) -> tuple[float, ...]:
    return tuple(pytest.approx(v, abs=1e-9) for v in truth(k, 6)[0])  # type: ignore[misc]


# --- time-window mode ------------------------------------------------------------------------


def window_stream(cycles: range) -> list[FramePart]:
    return [p for k in cycles for p in parts_of(k, 6, False)]


def test_window_mode_pairs_frames_of_a_burst() -> None:
    pairer = Pairer(codec(6, False).layout, PairingConfig(window_s=0.0005))
    samples = run(pairer, window_stream(range(5)))
    assert len(samples) == 5
    for k, s in enumerate(samples):
        measured, feedforward = truth(k, 6)
        assert s.counter is None
        assert s.measured == pytest.approx(measured, abs=1e-9)
        assert s.feedforward == pytest.approx(feedforward, abs=1e-9)


def test_window_mode_missing_duplicate_and_late() -> None:
    pairer = Pairer(codec(6, False).layout, PairingConfig(window_s=0.0005))
    c0, c1, c2 = (parts_of(k, 6, False) for k in range(3))
    parts = [
        *c0,
        at(c0[1], c0[1].t + 2e-4),  # late copy of a frame of the emitted cycle 0
        *c1[:-1],  # cycle 1 lacks its last frame
        c2[0],
        at(c2[0], c2[0].t + 1e-5),  # duplicate within the window
        *c2[1:],
    ]
    samples = run(pairer, parts)
    assert len(samples) == 2
    assert samples[1].measured == pytest.approx(truth(2, 6)[0], abs=1e-9)
    assert samples[1].gap == 1
    stats = pairer.stats()
    assert (stats.late, stats.incomplete, stats.duplicate, stats.missed) == (1, 1, 1, 0)


def test_window_mode_frame_after_the_window_starts_a_new_cycle() -> None:
    pairer = Pairer(codec(6, False).layout, PairingConfig(window_s=0.0001))
    c0 = parts_of(0, 6, False)  # frames 50 us apart: only two fit a 100 us window
    assert run(pairer, list(c0)) == []
    assert pairer.stats().incomplete == 1


def test_window_mode_stray_frame_just_before_a_burst_costs_one_cycle() -> None:
    # No counter to tell it apart: the stray frame anchors a window 0.45 ms before cycle 3, the
    # burst's last frames fall out of it (dropped), the rest opens a cycle that cannot complete
    # (dropped): cycle 3 is lost, a run of 2; cycle 4 pairs normally.
    parts = window_stream(range(6))
    t = parts_of(3, 6, False)[0].t - 0.00045
    garbage = stray(0, b"\x00" * 8, t, with_counter=False)
    assert garbage is not None
    pairer = Pairer(codec(6, False).layout, PairingConfig(window_s=0.0005, fault_after=3))
    samples = []
    runs = []
    for p in sorted([*parts, garbage], key=lambda p: p.t):
        if (s := pairer.push(p)) is not None:
            samples.append(s)
        runs.append(pairer.consecutive_incomplete)
    assert [s.measured for s in samples] == [
        pytest.approx(truth(k, 6)[0], abs=1e-9) for k in (0, 1, 2, 4, 5)
    ]
    assert samples[3].gap == 2 and max(runs) == 2 and not pairer.fault


def test_window_mode_stray_frame_within_the_last_window_is_late() -> None:
    parts = window_stream(range(4))
    garbage = stray(2, b"\x00" * 8, parts_of(1, 6, False)[-1].t + 1e-4, with_counter=False)
    assert garbage is not None
    pairer = Pairer(codec(6, False).layout, PairingConfig(window_s=0.0005))
    samples = run(pairer, sorted([*parts, garbage], key=lambda p: p.t))
    assert len(samples) == 4
    assert pairer.stats().late == 1


@settings(max_examples=300, deadline=None)  # shared 2-core CI machine: no per-example deadline
@given(
    payload=st.binary(min_size=8, max_size=8),
    slot=st.integers(0, 3),
    t=st.floats(-0.001, 0.010),
)
def test_window_mode_one_injected_frame_costs_at_most_one_cycle_and_never_a_fault(
    payload: bytes, slot: int, t: float
) -> None:
    """Without a counter a stray frame can anchor a window early: at most one sample is lost
    and the run of incomplete cycles stays below 3 (no fault for any fault_after >= 3)."""
    n = 10
    parts = window_stream(range(n))
    part = stray(slot, payload, t, with_counter=False)
    assume(part is not None)
    assert part is not None
    pairer = Pairer(codec(6, False).layout, PairingConfig(window_s=0.0005, fault_after=3))
    samples = []
    for p in sorted([*parts, part], key=lambda p: p.t):
        if (s := pairer.push(p)) is not None:
            samples.append(s)
        assert not pairer.fault
    assert len(samples) >= n - 1
    genuine = [s for s in samples if s.measured == truth_of_window(s)]
    assert len(genuine) >= n - 2  # at most one more carries the stray frame's values


def truth_of_window(sample: PairedSample) -> tuple[float, ...]:
    k = round((sample.t - 3 * SPACING) / PERIOD)  # t: the last frame of the burst
    return tuple(pytest.approx(v, abs=1e-9) for v in truth(k, 6)[0])  # type: ignore[misc]


@pytest.mark.parametrize(
    "field", ["window_s", "max_open", "max_age_s", "resync_gap_s", "fault_after", "max_jump"]
)
def test_config_is_checked(field: str) -> None:
    with pytest.raises(ConfigError) as info:
        Pairer(codec().layout, dataclasses.replace(PairingConfig(), **{field: 0}))
    assert info.value.key == f"pairing.{field}"
