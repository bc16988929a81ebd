"""The metric code of ``bench.compute`` on tiny inputs whose answers are known."""

from __future__ import annotations

import json
import math
import queue
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from bench import compute as c

ROOT = Path(__file__).resolve().parents[2]

STATUS = """Name:\tpython
VmPeak:\t  512000 kB
VmHWM:\t   48000 kB
VmRSS:\t   45312 kB
Threads:\t3
"""

HIL_OUT = (
    "=============================== HIL measurements ===============================\n"
    "can-utils echo on vcan0: cangen -g 0 sent 20000 frames in 0.28 s (70799 frames/s); "
    "candump got 6894 in 0.22 s (30819 frames/s)\n"
    "loaded bus: robot 1000 frames/s + cangen at 10% of the echo rate (30819 frames/s: target "
    "3082/s, achieved ~nan/s); 2 of 2 collisions detected (+4 cycles, +3 cycles); stop latency "
    "quiet 49.9 ms, loaded 4420.9 ms = 136251x the can-utils echo time per frame (32 µs), "
    "88.6x the quiet bus\n"
)


# ------------------------------------------------------------------ percentiles and ratios


def test_percentile_is_nearest_rank() -> None:
    values = [float(v) for v in range(100, 0, -1)]  # 100 .. 1, unsorted on purpose
    assert c.percentile(values, 0.5) == 50.0
    assert c.percentile(values, 0.99) == 99.0
    assert c.percentile(values, 1.0) == 100.0
    assert c.percentile(values, 0.0) == 1.0
    # With 20 values p99 is the maximum: one slow trial in 20 is the p99.
    assert c.percentile([1.0] * 19 + [7.0], 0.99) == 7.0
    assert c.percentile([3.0], 0.99) == 3.0


def test_percentile_refuses_nonsense() -> None:
    with pytest.raises(ValueError):
        c.percentile([], 0.5)
    with pytest.raises(ValueError):
        c.percentile([1.0], 1.5)


def test_spread_median_interpolates_p99_and_max_do_not() -> None:
    s = c.spread([4.0, 1.0, 3.0, 2.0])
    assert s == {"p50": 2.5, "p99": 4.0, "max": 4.0, "n": 4.0}


def test_ratio_is_measured_over_baseline() -> None:
    assert c.ratio(30.0, 10.0) == 3.0
    assert c.ratio(5.0, 20.0) == 0.25
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            c.ratio(1.0, bad)


def test_realtime_multiple_from_known_durations() -> None:
    assert c.realtime_multiple(20.0, 0.5) == 40.0  # 20 s of data in 0.5 s: 40× real time
    assert c.realtime_multiple(3.0, 3.0) == 1.0
    with pytest.raises(ValueError):
        c.realtime_multiple(1.0, 0.0)


def test_frame_limit_of_a_1_mbit_bus() -> None:
    # 8-byte classic frames, 11-bit ID: 111 bits nominal, 135 with worst-case stuffing.
    assert c.frame_limit(1e6) == pytest.approx(1e6 / 111)
    assert c.frame_limit(1e6, worst_case=True) == pytest.approx(1e6 / 135)
    assert 8000 < c.frame_limit(1e6) < 9100


def test_figure_flags_met_and_missed_targets() -> None:
    ok = c.Figure("detector_step_6j_us", "step", "µs", 4.0, 2.0, "floor").finish()
    assert ok.met is True and ok.ratio == 2.0 and ok.target == "<= 5"
    missed = c.Figure("replay_csv_x_realtime", "csv", "×", 40.0, 400.0, "numpy").finish()
    assert missed.met is False and missed.ratio == 0.1 and missed.at_reference is None
    rows = c.table(c.Report(figures=[missed]))
    assert "**MISSED**" in rows[-1]


def test_a_figure_at_the_reference_speed_is_its_ratio_times_the_reference_baseline() -> None:
    # a slow day: the bare loop takes 3 µs; the step's 9 µs is 3 floors, 3.48 µs at the speed
    # of the day the targets were set (floor 1.16 µs): met there, missed here
    f = c.Figure("detector_step_6j_us", "step", "µs", 9.0, 3.0, "floor").finish()
    assert f.met is False
    assert f.at_reference == pytest.approx(3.0 * c.REFERENCE_BASELINE["detector_step_6j_us"])
    assert f.met_at_reference is True
    assert "3.48: met" in c.table(c.Report(figures=[f]))[-1]
    g = c.Figure("replay_candump_x_realtime", "log", "×", 10.0, 20.0, "reader").finish()
    assert g.at_reference == pytest.approx(0.5 * 55.17) and g.met_at_reference is False


# ------------------------------------------------------------------ RSS


def test_side_by_side_timing_alternates_the_order_of_each_round() -> None:
    calls: list[str] = []
    a_b = [lambda: calls.append("a"), lambda: calls.append("b")]
    times = c.timed_side_by_side(a_b, 3)
    assert calls == ["a", "b", "b", "a", "a", "b"]
    assert [len(t) for t in times] == [3, 3] and all(x >= 0 for t in times for x in t)


def test_parse_vm_rss_reads_kilobytes_as_bytes() -> None:
    assert c.parse_vm_rss(STATUS) == 45312 * 1024
    assert c.parse_vm_rss(STATUS, "VmHWM") == 48000 * 1024
    with pytest.raises(ValueError):
        c.parse_vm_rss("Name:\tx\n")


def test_read_rss_sees_memory_being_touched() -> None:
    before = c.read_rss()
    block = bytearray(64 * 2**20)  # zero-filled by calloc: touch the pages
    for i in range(0, len(block), 4096):
        block[i] = 1
    after = c.read_rss()
    assert after - before > 48 * 2**20
    assert c.read_rss("VmHWM") >= after
    del block


# ------------------------------------------------------------------ "no sample lost"


def test_offer_tail_drops_like_a_full_socket_buffer() -> None:
    q: queue.Queue[int] = queue.Queue(maxsize=3)
    kept = [c.offer(q, i) for i in range(5)]
    assert kept == [True, True, True, False, False]
    assert [q.get_nowait() for _ in range(3)] == [0, 1, 2]  # the oldest stay


def _pipeline_tally(drop: set[int]) -> c.InputTally:
    """50 cycles through the daemon's Pipeline, with the frames in ``drop`` left out."""
    from vcs_edge.config import load_config
    from vcs_edge.pipeline import Pipeline

    config = load_config(c.CONFIG)
    codec = config.codec()
    pipe = Pipeline.from_config(config)
    cycles, sent = 50, 0
    for k in range(cycles):
        for s, msg in enumerate(codec.encode_cycle([0.5] * 6, [0.5] * 6, counter=k)):
            msg.timestamp = 1.0 + k * 1e-3 + s * 1e-5
            sent += 1
            if k * 4 + s not in drop:
                pipe.feed(msg)
    stats = pipe.pairer.stats()
    return c.InputTally(
        cycles,
        sent,
        len(drop),
        pipe.frames,
        stats.samples,
        incomplete=stats.incomplete,
        missed=stats.missed,
    )


def test_complete_input_loses_nothing() -> None:
    tally = _pipeline_tally(set())
    assert tally.samples == 50 and tally.lost_samples == 0
    assert c.no_sample_lost(tally)


def test_one_dropped_frame_is_a_lost_sample() -> None:
    tally = _pipeline_tally({20 * 4 + 2})  # VCS_FfCurrent1 of cycle 20
    assert tally.lost_samples == 1
    assert tally.incomplete + tally.missed >= 1
    assert not c.no_sample_lost(tally)


def test_other_kinds_of_loss() -> None:
    good = c.InputTally(10, 40, 0, 40, 10)
    assert c.no_sample_lost(good)
    assert not c.no_sample_lost(c.InputTally(10, 40, 0, 40, 10, drained=False))
    assert not c.no_sample_lost(c.InputTally(10, 40, 0, 40, 10, faults=1))
    assert not c.no_sample_lost(c.InputTally(10, 40, 2, 38, 10))  # dropped at the queue
    bare = c.InputTally(10, 40, 3, 37, None)
    assert bare.lost_samples == 1 and not c.no_sample_lost(bare)


def test_worker_keeps_up_at_a_low_rate_and_loses_with_a_tiny_buffer() -> None:
    def worker(spec: dict[str, Any]) -> dict[str, Any]:
        out = subprocess.run(
            [sys.executable, "-m", "bench.compute", "--worker", json.dumps(spec)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        ).stdout
        result: dict[str, Any] = json.loads(out.splitlines()[-1])
        return result

    fine = worker({"mode": "daemon", "rate": 2000, "seconds": 0.3})
    assert fine["ok"], fine
    assert fine["tally"]["samples"] == fine["tally"]["cycles_sent"] == 150
    assert 0 < fine["cpu_share"] < 1.0 and fine["rss_peak"] >= fine["rss_python_can"]
    # A 2-frame receive queue fed in 1 ms ticks of 8 frames must overflow.
    lossy = worker({"mode": "daemon", "rate": 8000, "seconds": 0.3, "rcvbuf": 2})
    assert not lossy["ok"]
    assert lossy["tally"]["frames_dropped"] > 0 and lossy["lost_samples"] > 0


# ------------------------------------------------------------------ search and HIL parsing


def test_search_finds_the_capacity_and_retries_a_stall() -> None:
    tried: list[float] = []
    stalled: set[float] = set()

    def attempt(rate: float) -> dict[str, Any]:
        tried.append(rate)
        if rate == 9000.0 * 1.5 and rate not in stalled:  # one stall at 13,500: retried
            stalled.add(rate)
            return {"ok": False, "rate": rate}
        return {"ok": rate <= 20000.0, "rate": rate}

    best, trials = c.search_max_rate(attempt, 9000.0, step=1.5, tolerance=1.05, max_trials=30)
    assert best is not None and 20000.0 / 1.05 <= best <= 20000.0
    assert tried.count(13500.0) == 2 and len(trials) == len(tried)


def test_search_downwards_and_trial_budget() -> None:
    best, _ = c.search_max_rate(
        lambda r: {"ok": r <= 3000.0}, 9000.0, step=2.0, tolerance=1.1, max_trials=40
    )
    assert best is not None and 3000.0 / 1.1 <= best <= 3000.0
    _, few = c.search_max_rate(
        lambda r: {"ok": True}, 9000.0, step=2.0, tolerance=1.1, max_trials=3
    )
    assert len(few) == 3


def test_parse_hil_ratios() -> None:
    hil = c.parse_hil(HIL_OUT)
    assert hil["quiet_over_echo"] == pytest.approx(49.9e3 / 32)
    assert hil["loaded_over_echo"] == pytest.approx(4420.9e3 / 32)
    assert hil["loaded_over_quiet"] == 88.6
    assert hil["echo_frames_per_s"] == 30819.0
    with pytest.raises(ValueError):
        c.parse_hil("no figures here")


def test_the_median_trial_is_a_real_trial_of_median_cpu() -> None:
    trials = [{"cpu_share": v, "run": k} for k, v in enumerate([0.3, 0.1, 0.2])]
    assert c.median_trial(trials) == {"cpu_share": 0.2, "run": 2}
    assert c.median_trial(trials[:2]) == {"cpu_share": 0.1, "run": 1}  # the lower middle
    assert c.median_trial(trials[:1]) is trials[0]
