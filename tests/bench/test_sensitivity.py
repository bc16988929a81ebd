"""bench.sensitivity: the force at each joint's first trip on a known ramp, and the medians."""

from __future__ import annotations

from typing import Any

from bench.sensitivity import FirstTrips, median_or_none, summarise, table
from vcs_edge.detector.motion import STEADY


def _ramp(t: float, t0: float = 1.0, rate: float = 200.0, peak: float = 500.0) -> float:
    return min(peak, max(0.0, rate * (t - t0)))


def _run_ramp(trip_from: dict[int, float], false_at: dict[int, float]) -> FirstTrips:
    """1 kHz samples over 0..3 s of a 200 N/s ramp from t = 1 s; joint j trips at every
    sample from trip_from[j] on, and once at false_at[j] (before the ramp)."""
    ft = FirstTrips(3, t_from=1.0)
    for k in range(3001):
        t = k / 1000
        coll = tuple(
            (j in trip_from and t >= trip_from[j]) or false_at.get(j) == t for j in range(3)
        )
        ft.update(t, _ramp(t), coll, (STEADY,) * 3)
    return ft


def test_force_at_first_trip_is_read_on_the_ramp() -> None:
    ft = _run_ramp({0: 1.25, 2: 1.6}, {1: 0.5})
    d = ft.as_dict()
    assert d["force_n"] == [50.0, None, 120.0]  # 200 N/s × 0.25 s and × 0.6 s; J2 never
    assert d["t"] == [1.25, None, 1.6]
    assert d["motion"] == ["STEADY", None, "STEADY"]
    assert d["false_trips_before_ramp"] == [0, 1, 0]  # J2's trip at 0.5 s is not a detection
    assert d["stop"] == {"t": 1.25, "force_n": 50.0, "joints": [1]}


def test_a_trip_at_the_ramp_start_counts_and_later_trips_do_not_move_it() -> None:
    ft = _run_ramp({1: 1.0}, {})
    d = ft.as_dict()
    assert d["t"][1] == 1.0 and d["force_n"][1] == 0.0
    assert d["false_trips_before_ramp"] == [0, 0, 0]


def test_trips_before_the_ramp_do_not_make_the_stop() -> None:
    ft = _run_ramp({}, {0: 0.2, 2: 0.9})
    d = ft.as_dict()
    assert d["stop"] is None and d["force_n"] == [None, None, None]
    assert d["false_trips_before_ramp"] == [1, 0, 1]


def test_median_ignores_undetected_seeds() -> None:
    assert median_or_none([None, 10.0, 30.0, 20.0]) == 20.0
    assert median_or_none([40.0, 10.0]) == 25.0
    assert median_or_none([None, None]) is None


def _run(case: str, seed: int, basic: list[float | None], adaptive: list[float | None]) -> Any:
    def mode(forces: list[float | None]) -> dict[str, Any]:
        got = [(f, j + 1) for j, f in enumerate(forces) if f is not None]
        stop = min(got) if got else None
        return {
            "force_n": forces,
            "false_trips_before_ramp": [0] * len(forces),
            "stop": None if stop is None else {"t": 1.0, "force_n": stop[0], "joints": [stop[1]]},
        }

    return {"case": case, "seed": seed, "modes": {"basic": mode(basic), "adaptive": mode(adaptive)}}


def test_summary_is_the_per_joint_median_over_seeds_with_counts() -> None:
    runs = [
        _run("a@200", 1, [300.0, None], [20.0, 60.0]),
        _run("a@200", 2, [320.0, None], [30.0, None]),
        _run("a@200", 3, [310.0, 400.0], [25.0, 80.0]),
        _run("b@200", 1, [None, None], [10.0, 10.0]),
    ]
    s = summarise(runs, 2)
    assert list(s) == ["a@200", "b@200"]
    j1, j2 = s["a@200"]["basic"]["joints"]
    assert (j1["median_n"], j1["min_n"], j1["max_n"], j1["detected"]) == (310.0, 300.0, 320.0, 3)
    assert (j2["median_n"], j2["detected"], j2["of"]) == (400.0, 1, 3)
    assert s["a@200"]["adaptive"]["joints"][1]["median_n"] == 70.0
    assert s["a@200"]["adaptive"]["stop_median_n"] == 25.0
    assert s["b@200"]["basic"]["stop_median_n"] is None
    md = table({"n_joints": 2, "summary": s})
    assert "| a@200 | basic | 310 | 400 (1/3) | 310 |" in md
    assert "| b@200 | basic | — | — | — |" in md
