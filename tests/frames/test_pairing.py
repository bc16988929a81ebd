"""Pairing frames into one sample per control cycle, under missing, late, duplicate and
reordered frames, counter wraparound and time-window mode."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vcs_edge.errors import ConfigError
from vcs_edge.frames import (
    Codec,
    FramePart,
    Pairer,
    PairingConfig,
    Sample,
    default_spec,
    load_database,
)

from .conftest import DEFAULT_DBC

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


def run(pairer: Pairer, parts: list[FramePart]) -> list[Sample]:
    return [s for p in parts if (s := pairer.push(p)) is not None]


def assert_is_cycle(sample: Sample, k: int, n: int = 6) -> None:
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


def test_duplicate_frame_is_counted_and_first_copy_wins() -> None:
    pairer = Pairer(codec().layout)
    first = parts_of(2)[1]
    impostor = dataclasses.replace(first, measured=(9.0, 9.0))
    parts = [*parts_of(2)[:2], impostor, *parts_of(2)[2:]]
    samples = run(pairer, parts)
    assert len(samples) == 1
    assert_is_cycle(samples[0], 2)
    assert pairer.stats().duplicate == 1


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


def test_without_silence_a_backward_counter_is_late() -> None:
    pairer = Pairer(codec().layout)
    run(pairer, stream(range(10, 12)))
    backwards = [at(p, 0.012 + i * SPACING) for i, p in enumerate(parts_of(3))]
    assert run(pairer, backwards) == []
    assert pairer.stats().late == 4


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
@given(st.permutations(range(6)))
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
        assert stats.samples + stats.incomplete + stats.missed == last - first + 1
        assert stats.late >= len([k for k in ks if k < first])


def _crossed(parts: list[FramePart], counter: int) -> bool:
    idx = [i for i, p in enumerate(parts) if p.counter == counter]
    return any(parts[i].counter != counter for i in range(idx[0], idx[-1] + 1))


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


@pytest.mark.parametrize(
    "field", ["window_s", "max_open", "max_age_s", "resync_gap_s", "fault_after"]
)
def test_config_is_checked(field: str) -> None:
    with pytest.raises(ConfigError) as info:
        Pairer(codec().layout, dataclasses.replace(PairingConfig(), **{field: 0}))
    assert info.value.key == f"pairing.{field}"
