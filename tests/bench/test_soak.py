"""bench.soak: false-stop counting with rearm, the trace, merging runs, and a tiny real run."""

from __future__ import annotations

from typing import Any

import pytest

from bench.soak import MODES, RunSpec, StopCounter, Trace, merge, plan_runs, run_one
from vcs_edge.detector import DetectorParams
from vcs_edge.detector.motion import MOVING, STEADY

NO = (False, False, False)


def _feed(counter: StopCounter, trips: dict[float, tuple[bool, ...]], until: float) -> None:
    """Every 1 ms sample up to ``until``, with the given trip vectors at the given times."""
    for k in range(round(until * 1000) + 1):
        t = k / 1000
        counter.update(t, trips.get(t, NO))


def test_trips_within_rearm_are_one_stop_with_the_union_of_joints() -> None:
    c = StopCounter(rearm_s=0.5)
    _feed(
        c,
        {
            1.0: (False, True, False),
            1.001: (False, True, False),
            1.3: (False, False, True),  # 0.3 s later: same stop, another joint
            1.9: (True, False, False),  # 0.6 s after the last trip: a new stop
            2.3: (True, False, False),  # 0.4 s later: same stop
        },
        until=3.0,
    )
    assert c.count == 2
    first, second = c.stops
    assert first["t"] == 1.0 and first["first_joints"] == [2] and first["joints"] == [2, 3]
    assert first["trips"] == 3 and first["last_trip_t"] == 1.3
    assert second["t"] == 1.9 and second["joints"] == [1] and second["last_trip_t"] == 2.3


def test_rearm_counts_from_the_last_trip_not_the_first() -> None:
    c = StopCounter(rearm_s=0.5)
    # a trip every 0.4 s for 2 s: never 0.5 s quiet, so one long stop
    _feed(c, {round(0.4 * k, 3): (True, False, False) for k in range(1, 6)}, until=2.5)
    assert c.count == 1
    assert c.stops[0]["trips"] == 5
    # exactly rearm_s of quiet is enough for a new stop
    c.update(2.0 + 0.5, (False, False, True))
    assert c.count == 2


def test_non_trip_samples_change_nothing() -> None:
    c = StopCounter()
    assert not c.update(0.1, NO)
    assert c.count == 0
    assert c.update(0.2, (True, False, False))
    assert not c.update(0.25, (True, False, False))
    assert c.count == 1


def test_trace_margin_skips_moving_and_resets_each_interval() -> None:
    tr = Trace(2, every_s=1.0)
    tr.observe((0.5, -0.2), (1.0, 1.0), (STEADY, STEADY))
    tr.observe((-0.9, 3.0), (1.0, 1.0), (STEADY, MOVING))  # J2 untested: no margin, |R| kept
    tr.record(1.0, (0.3, 0.4), (0.1, 0.2))
    assert tr.margin[-1] == [0.9, 0.2]
    assert tr.max_abs_r[-1] == [0.9, 3.0]
    assert tr.coll_bias[-1] == [0.3, 0.4] and tr.coll_ident[-1] == [0.1, 0.2]
    assert tr.next_t == 2.0
    tr.observe((0.1, 0.1), (0.5, 0.5), (STEADY, STEADY))
    tr.record(2.0, (0.3, 0.4), (0.1, 0.2))
    assert tr.margin[-1] == [0.2, 0.2]  # the interval's own maximum, not the run's


def _fake_run(
    run_id: str, sim_s: float, stops: dict[str, list[float]], margin: dict[str, list[float]]
) -> dict[str, Any]:
    modes = {}
    for mode in MODES:
        counter = StopCounter()
        for t in stops[mode]:
            counter.update(t, (True, False))
        modes[mode] = {
            "false_stops": counter.count,
            "stops": counter.stops,
            "trace": {"margin": [margin[mode]]},
        }
    return {
        "spec": {"run_id": run_id},
        "sim_s": sim_s,
        "complete": True,
        "contact_samples": 0,
        "modes": modes,
    }


def test_merged_two_process_result_is_the_sum() -> None:
    a = _fake_run(
        "r0",
        1800.0,
        {"basic": [], "adaptive": [10.0, 20.0]},
        {"basic": [0.1, 0.2], "adaptive": [0.9, 0.3]},
    )
    b = _fake_run(
        "r1",
        5400.0,
        {"basic": [5.0], "adaptive": [30.0]},
        {"basic": [0.4, 0.1], "adaptive": [0.5, 0.8]},
    )
    m = merge([a, b])
    assert m["sim_hours"] == 2.0
    assert m["modes"]["basic"]["false_stops"] == 1
    assert m["modes"]["adaptive"]["false_stops"] == 3
    assert m["modes"]["adaptive"]["per_run"] == {"r0": 2, "r1": 1}
    assert m["modes"]["adaptive"]["per_hour"] == 1.5
    assert [(s["run"], s["t"]) for s in m["modes"]["adaptive"]["stops"]] == [
        ("r0", 10.0),
        ("r0", 20.0),
        ("r1", 30.0),
    ]
    assert m["modes"]["adaptive"]["max_margin"] == [0.9, 0.8]
    assert m["modes"]["basic"]["max_margin"] == [0.4, 0.2]
    # merging is per-run additive: merging the merged halves' runs gives the same totals
    assert merge([b, a])["modes"]["adaptive"]["false_stops"] == 3


def test_plan_alternates_the_payload_sign_and_splits_the_hours() -> None:
    specs = plan_runs(10.0, 4, 1000.0, 30.0)
    assert [s.payload_error_pct for s in specs] == [10.0, -10.0, 10.0, -10.0]
    assert [s.model_seed for s in specs] == [1, 1, 2, 2]
    assert len({s.seed for s in specs}) == 4
    assert sum(s.duration_s for s in specs) == pytest.approx(36000.0)


def test_a_tiny_real_run_streams_both_modes() -> None:
    spec = RunSpec(
        "t",
        seed=3,
        payload_error_pct=-10.0,
        model_seed=1,
        duration_s=13.0,
        rate_hz=250.0,
        trace_every_s=1.0,
    )
    r = run_one(spec, DetectorParams(coll_bias0_a=1.0, coll_bias_floor_a=0.15))
    assert r["complete"] and r["sim_s"] == 13.0
    assert r["contact_samples"] == 0
    assert r["request_t"] == 3.0  # the start of cycle 1
    for mode in MODES:
        tr = r["modes"][mode]["trace"]
        assert len(tr["t"]) == 12 and all(len(row) == 6 for row in tr["coll_bias"])
        assert r["modes"][mode]["counters"]["samples"] == 13 * 250
    basic = r["modes"]["basic"]["trace"]["coll_bias"]
    adaptive = r["modes"]["adaptive"]["trace"]["coll_bias"]
    assert all(v == 1.0 for row in basic for v in row)  # Remark 3: no request, no change
    assert all(v == 1.0 for v in adaptive[10])  # t = 11 s: still learning (cycles 1-3)
    # t = 12 s: the set service applied the learned bias, never below the floor (D8)
    assert all(0.15 <= v < 1.0 for v in adaptive[11])
    assert r["modes"]["adaptive"]["final_state"]["bias_generation"] == 1
    assert r["drift"]["rows"][-1][1] < 1.0  # the friction is warming up


def test_a_stop_keeps_the_signals_around_it() -> None:
    from bench.soak import CONTEXT_S, _ContextRecorder
    from vcs_edge.detector.sensitivity import SensitivityState
    from vcs_edge.detector.values import Decision

    def decision(t: float, trip: bool) -> Decision:
        return Decision(
            t,
            (False, trip),
            (0.0, 0.3 if trip else 0.01),
            (0.2, 0.2),
            (0.2, 0.2),
            (0.05, 0.05),
            (0.15, 0.15),
            (STEADY, STEADY),
            SensitivityState.IDLE,
            1,
            False,
        )

    rec = _ContextRecorder(rate_hz=100.0)
    counter = StopCounter()
    for k in range(400):
        d = decision(k / 100, k == 200)
        rec.push(d)
        if counter.update(d.t, d.collision):
            rec.start(counter.stops[-1])
    rec.finish()
    (stop,) = counter.stops
    rows = stop["context"]
    assert rows[0]["t"] == 2.0 - CONTEXT_S + 0.01 and rows[-1]["t"] == 2.0 + CONTEXT_S
    assert [r["t"] for r in rows if r["trip"] == [True]] == [2.0]
    assert all(r["motion"] == ["STEADY"] and len(r["r"]) == 1 for r in rows)  # J2 only
    assert "_before" not in stop


# -- constant thresholds under drift and the next-morning restart ------------------------------


def test_constant_thresholds_sit_just_above_the_peak_and_the_margin_scales_them() -> None:
    from bench.soak import constant_thresholds

    thr = constant_thresholds([0.2, 0.05])
    assert set(thr) == {"+0", "+15"}
    assert thr["+0"] == pytest.approx([0.2 * 1.0001, 0.05 * 1.0001])
    assert thr["+15"] == pytest.approx([0.2 * 1.0001 * 1.15, 0.05 * 1.0001 * 1.15])


def test_constant_from_trace_commissions_on_the_first_intervals_and_counts_the_later() -> None:
    from bench.soak import constant_from_trace

    trace = {
        "every_s": 30.0,
        "t": [30.0, 60.001, 90.0, 120.0, 150.0],
        # J1 peaks at 0.10 A in the first 60 s; J2 at 0.20 A
        "max_abs_r": [[0.10, 0.20], [0.08, 0.15], [0.105, 0.10], [0.09, 0.25], [0.12, 0.21]],
    }
    out = constant_from_trace(trace, commission_s=60.0)
    assert out["peak"] == [0.10, 0.20]
    plain, margin = out["variants"]["+0"], out["variants"]["+15"]
    assert plain["intervals_tested"] == 3  # 60.001 rounds to the 60-s interval: commissioning
    assert plain["intervals_with_trip"] == 3
    assert [h["joints"] for h in plain["first_hits"]] == [[1], [2], [1, 2]]
    # +15 %: only J2's 0.25 A (> 0.23 A) and J1's 0.12 A (> 0.115 A) trip, both in later ones
    assert margin["intervals_with_trip"] == 2
    assert [h["t_end"] for h in margin["first_hits"]] == [120.0, 150.0]
    assert margin["closest"] == [
        round(0.12 / (0.10 * 1.0001 * 1.15), 4),
        pytest.approx(1.0869, abs=1e-4),
    ]
    with pytest.raises(ValueError):
        constant_from_trace(trace, commission_s=10.0)


def test_constant_monitor_counts_a_persistent_trip_once_and_waits_for_its_threshold() -> None:
    from bench.soak import ConstantMonitor

    c = ConstantMonitor(None, every_s=1.0)
    c.observe(0.0, (5.0, 5.0))  # not commissioned yet: no test
    assert c.counter.count == 0 and c.trip_samples == 0
    c.set_threshold([0.1, 0.2])
    for k in range(1, 1001):  # 1 s of J2 above its threshold: one stop, 1000 trip samples
        c.observe(k / 1000, (0.05, -0.3))
    c.record()
    assert c.counter.count == 1 and c.trip_samples == 1000
    assert c.counter.stops[0]["first_joints"] == [2]
    assert c.counter.stops[0]["abs_r"] == [0.3] and c.counter.stops[0]["threshold"] == [0.2]
    assert c.margin[-1] == [0.5, 1.5]
    c.observe(1.6, (0.11, 0.0))  # 0.6 s quiet: a new stop, on J1
    c.observe(1.7, (0.09, 0.1))
    c.record()
    assert c.counter.count == 2 and c.trip_samples == 1001
    assert c.margin[-1] == [1.1, 0.5]  # the new interval's own maximum
    assert c.as_dict()["false_stops"] == 2


def test_the_store_round_trip_keeps_the_state_exactly() -> None:
    from bench.soak import store_round_trip
    from vcs_edge.detector.values import DetectorState

    state = DetectorState.from_dict(
        {
            "bias_generation": 2,
            "learning_interrupted": False,
            "joints": [
                {
                    "coll_bias": 0.1 + k / 3,
                    "coll0": 1.0,
                    "target": 0.1 + k / 3,
                    "coll_ident": 0.1 + k / 7,
                    "t_adapt": 12.345678901234,
                    "adapting": k == 0,
                    "learned": True,
                }
                for k in range(3)
            ],
        }
    )
    assert store_round_trip(state) == state


def test_a_tiny_restart_restores_the_warm_learning_in_the_cold_phase() -> None:
    from bench.soak import RESTART_CONSTANTS, RESTART_DETECTORS, RestartSpec, run_restart

    spec = RestartSpec(
        "t",
        seed=3,
        payload_error_pct=10.0,
        model_seed=1,
        warm_s=13.0,
        cold_s=4.0,
        rate_hz=250.0,
        trace_every_s=1.0,
        commission_s=2.0,
        seed_b=1003,
    )
    r = run_restart(spec, DetectorParams(coll_bias0_a=1.0, coll_bias_floor_a=0.15))
    a, b = r["phase_a"], r["phase_b"]
    assert a["request_t"] == 3.0 and a["round_trip_exact"]
    saved = a["saved_state"]
    assert saved["bias_generation"] == 1 and all(j["learned"] for j in saved["joints"])
    assert a["drift_factors_at_end"][0] < 0.851  # phase A ran warm (Coulomb −15 % reached)
    assert b["drift"]["rows"][0][1] > 0.99  # phase B starts cold
    methods = b["methods"]
    assert set(methods) == set(RESTART_DETECTORS) | set(RESTART_CONSTANTS)
    # the restored detector applies A's learned bias (≥ the floor) from its first sample on
    learned = [max(0.15, j["coll_bias"]) for j in saved["joints"]]
    first = methods["restored"]["trace"]["coll_bias"][0]
    assert first == pytest.approx(learned, abs=1e-5) and all(v < 1.0 for v in first)
    assert methods["restored"]["final_state"]["bias_generation"] == 1
    assert all(v == 1.0 for v in methods["basic"]["trace"]["coll_bias"][-1])  # Coll_bias0
    assert methods["relearned"]["trace"]["coll_bias"][-1] == [1.0] * 6  # still learning
    assert b["relearn_request_t"] == 3.0
    # the warm constants are A's peak; the cold ones are commissioned on B's first 2 s
    thr = methods["const_warm+0"]["threshold"]
    assert thr == pytest.approx([v * 1.0001 for v in a["peak_abs_r"]], abs=2e-5)
    assert methods["const_cold+0"]["threshold"] is not None
    assert methods["const_cold+15"]["threshold"] == pytest.approx(
        [v * 1.15 for v in methods["const_cold+0"]["threshold"]], abs=2e-5
    )
    assert b["contact_samples"] == 0
