"""False-alarm soak: hours of collision-free cyclic work, basic and adaptive detectors side by side.

    python -m bench.soak [--quick] [--robot ARM] [--hours H] [--runs N] [--workers W] [--rate HZ]
                         [--out FILE]
    python -m bench.soak --restart-cold [--warm-min M] [--cold-min M] [--runs N] [--workers W]

Each run simulates the ``soak`` preset (the left→right NR line, friction warming up from a cold
start, ``vcs_edge.sim`` ThermalDrift) with the controller's declared payload off by +10 % or
−10 % (``payload_error_pct``, Remark 1), and streams every sample into two detectors built from
the same parameters (``configs/ns12.yaml`` by default, the daemon's robot):

* ``basic``: no adaptation request, Coll_bias = Coll_bias0 for ever (Remark 3);
* ``adaptive``: an adaptation request at the start of cycle ``REQUEST_CYCLE``, learning over
  ``learning_cycles`` cycles (eq. 15), then the adaptation of eqs. 14 and 16, which keeps
  running for the rest of the run.

Nothing is held per sample: false stops are counted as they happen (a new stop needs
``REARM_S`` without any trip, the daemon's event rearm), and every ``trace_every_s`` the
applied Coll_bias, the learned Coll_ident and the interval's closest approach to the
threshold (max |R|/S_coll over tested samples) are stored per joint. The robot never stops:
a false stop is counted and the run goes on, so one run shows every stop a shift would see.

Runs are spread over worker processes (``--workers``) and merged; the merged counts are the sums
of the per-run counts. The full run writes ``bench/results/soak.json`` and the figures
``docs/img/soak-coll-bias.png`` and ``docs/img/soak-margin.png``; ``--quick`` (CI smoke test,
< 20 s) writes nothing unless ``--out`` is given, and also runs a short ``--restart-cold``.

``--restart-cold``, the "next morning" restart (commissioned warm, restarted cold). For each of the
soak's robots (same payload plan, controller-model draws and noise seeds as ``plan_runs``):

* phase A, ``--warm-min`` of work on a fully warm robot (``warm_start`` = 4 h): an adaptive
  detector gets its request at cycle ``REQUEST_CYCLE`` and learns/adapts; its state is then
  exported and sent through the daemon store's JSON round trip (``DetectorState.as_dict`` →
  ``json`` → ``from_dict``), as at a daemon shutdown. The per-joint peak |R| over A after the
  warm-up commissions constant thresholds (``bench.metrics.zero_fa_threshold``, +0 % and +15 %);
* phase B, a new simulation from cold (``warm_start`` = 0, noise seed + ``B_SEED_OFFSET``) for
  ``--cold-min``: ``restored`` (the adaptive detector restored from A, what the daemon does at
  start), ``basic`` (fresh, no request), ``relearned`` (fresh, request at cycle 1 of B: what a user
  would do after a long stop) and the constant thresholds from A (``const_warm+0``/``+15``), plus
  constants commissioned on B's own first ``COMMISSION_S`` (``const_cold+0``/``+15``, tested from
  then on only). False stops are counted as in the soak (``REARM_S``).

It writes ``bench/results/soak-restart.json`` and ``docs/img/soak-restart.png``. With
``bench/results/soak.json`` present it also reports what a constant threshold commissioned on
the first ``COMMISSION_S`` of each cold soak run would have done over the rest of it
(``constant_from_trace``: the soak's per-interval max |R| covers every sample after the warm-up,
MOVING included, which is exactly what the constant baseline tests).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bench.common import (
    command_line,
    fan_out,
    named,
    pyplot,
    run_metadata,
    samples_with_request,
    save_figure,
    simulation_parser,
    trip_decision,
    utc_now,
    write_json,
)
from vcs_edge.daemon.store import StateStore
from vcs_edge.detector import Detector, DetectorParams
from vcs_edge.detector.merger import EventMerger
from vcs_edge.detector.motion import MOVING
from vcs_edge.detector.values import Decision, DetectorState

MODES = ("basic", "adaptive")
REARM_S = 0.5
"""A trip this long after the previous one is a new stop (configs/ns12.yaml events.rearm_s)."""
REQUEST_CYCLE = 1
"""0-based cycle at whose first sample the adaptive detector gets its request: cycle 0 starts
with the detector's warm-up (Remark 2), during which the bias block does not learn."""
CONTEXT_S = 1.0
"""Seconds of detector signals kept before and after each false stop, for the report."""
CONTEXT_EVERY_S = 0.01
"""Subsampling of that context (one row per 10 ms)."""
MAX_CONTEXTS = 10
"""Per run and mode: the first this-many stops keep their context."""
OUT = Path("bench/results/soak.json")
IMG_BIAS = Path("docs/img/soak-coll-bias.png")
IMG_MARGIN = Path("docs/img/soak-margin.png")
RESTART_OUT = Path("bench/results/soak-restart.json")
IMG_RESTART = Path("docs/img/soak-restart.png")


WARM_START_S = 4 * 3600.0
"""Phase A of --restart-cold: this much warm-up already done (5 τ of ThermalDrift: fully warm)."""
COMMISSION_S = 600.0
"""A constant threshold is commissioned on this much work: the first 10 minutes of a shift."""
CONST_MARGINS = (0.0, 0.15)
"""Margins on the commissioned constant threshold: none, and bench.detection's FREE_MARGIN."""
B_SEED_OFFSET = 1000
"""Phase B's noise seed is phase A's + this (another shift: new noise, the same robot)."""


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One simulated robot: a cold start, a payload declaration error and a noise seed."""

    run_id: str
    seed: int
    payload_error_pct: float
    model_seed: int
    duration_s: float
    rate_hz: float
    trace_every_s: float
    scenario: str = "soak"
    arm: str = "ns12"  # the simulated arm (vcs_edge.sim.arms)


def plan_runs(
    hours: float,
    runs: int,
    rate_hz: float,
    trace_every_s: float,
    seed0: int = 1,
    arm: str = "ns12",
) -> list[RunSpec]:
    """``runs`` equal runs over ``hours`` in total: payload +10/−10 % alternating, and a new
    controller-model draw (``model_seed``) every two runs, so each model error sees both signs."""
    each = hours * 3600.0 / runs
    out = []
    for k in range(runs):
        sign = 1.0 if k % 2 == 0 else -1.0
        out.append(
            RunSpec(
                run_id=f"r{k}",
                seed=seed0 + k,
                payload_error_pct=10.0 * sign,
                model_seed=1 + k // 2,
                duration_s=each,
                rate_hz=rate_hz,
                trace_every_s=trace_every_s,
                arm=arm,
            )
        )
    return out


# -- metrics (pure, tested on synthetic input) ------------------------------------------------


class StopCounter:
    """Trip samples → false stops. A stop opens at a trip when no trip came in the last
    ``rearm_s``; it gathers the joints of every trip until ``rearm_s`` passes without one."""

    def __init__(self, rearm_s: float = REARM_S) -> None:
        self.stops: list[dict[str, Any]] = []
        self._merger = EventMerger(rearm_s)

    def update(self, t: float, collision: Sequence[bool]) -> bool:
        """One sample; True if a new stop starts at it. Call it only for samples with a trip
        (the others cannot open or extend a stop), or for every sample: same result."""
        if True not in collision:
            return False
        joints = [j + 1 for j, c in enumerate(collision) if c]
        new = self._merger.feed(trip_decision(t, collision))
        if new:
            self.stops.append(
                {"t": t, "first_joints": joints, "joints": joints, "last_trip_t": t, "trips": 1}
            )
        else:
            stop = self.stops[-1]
            stop["joints"] = sorted(set(stop["joints"]) | set(joints))
            stop["last_trip_t"] = t
            stop["trips"] += 1
        return new

    @property
    def count(self) -> int:
        return len(self.stops)


class Trace:
    """Per joint, every ``every_s``: the applied Coll_bias at that sample and the interval's
    largest |R|/S_coll over samples where the test ran (not MOVING, not warming up) and its
    largest |R| over all samples after warm-up (the residue level the drift moves)."""

    def __init__(self, n_joints: int, every_s: float) -> None:
        self.n = n_joints
        self.every_s = every_s
        self.next_t = every_s
        self.t: list[float] = []
        self.coll_bias: list[list[float]] = []
        self.coll_ident: list[list[float]] = []
        self.margin: list[list[float]] = []
        self.max_abs_r: list[list[float]] = []
        self._margin = [0.0] * n_joints
        self._abs_r = [0.0] * n_joints

    def observe(
        self, residue: Sequence[float], s_coll: Sequence[float], motion: Sequence[Any]
    ) -> None:
        m = self._margin
        a = self._abs_r
        for j in range(self.n):
            r = residue[j]
            if r < 0.0:
                r = -r
            if r > a[j]:
                a[j] = r
            if motion[j] is not MOVING and r > m[j] * s_coll[j]:
                m[j] = r / s_coll[j]

    def record(self, t: float, coll_bias: Sequence[float], coll_ident: Sequence[float]) -> None:
        self.t.append(round(t, 3))
        self.coll_bias.append([round(v, 5) for v in coll_bias])
        self.coll_ident.append([round(v, 5) for v in coll_ident])
        self.margin.append([round(v, 4) for v in self._margin])
        self.max_abs_r.append([round(v, 4) for v in self._abs_r])
        self._margin = [0.0] * self.n
        self._abs_r = [0.0] * self.n
        self.next_t += self.every_s

    def as_dict(self) -> dict[str, Any]:
        return {
            "every_s": self.every_s,
            "t": self.t,
            "coll_bias": self.coll_bias,
            "coll_ident": self.coll_ident,
            "margin": self.margin,
            "max_abs_r": self.max_abs_r,
        }


def _context_row(d: Any, joints: Sequence[int]) -> dict[str, Any]:
    """A compact view of one Decision for the joints of a stop (1-based)."""
    return {
        "t": round(d.t, 4),
        "trip": [bool(d.collision[j - 1]) for j in joints],
        "r": [round(d.residue[j - 1], 4) for j in joints],
        "s_coll": [round(d.s_coll[j - 1], 4) for j in joints],
        "m_err": [round(d.m_err[j - 1], 4) for j in joints],
        "coll_bias": [round(d.coll_bias[j - 1], 4) for j in joints],
        "motion": [d.motion[j - 1].name for j in joints],
    }


def _subsample(rows: Iterable[Any], every_s: float) -> list[Any]:
    out = []
    next_t = -math.inf
    for d in rows:
        if d.t >= next_t:
            out.append(d)
            next_t = d.t + every_s
    return out


class _ContextRecorder:
    """Keeps CONTEXT_S of decisions before each stop and collects CONTEXT_S after it."""

    def __init__(self, rate_hz: float) -> None:
        self.ring: deque[Any] = deque(maxlen=max(1, round(CONTEXT_S * rate_hz)))
        self.open: tuple[dict[str, Any], list[Any], float] | None = None
        self.kept = 0

    def push(self, d: Any) -> None:
        self.ring.append(d)
        if self.open is not None:
            _, after, until = self.open
            after.append(d)
            if d.t >= until:
                self._close()

    def start(self, stop: dict[str, Any]) -> None:
        if self.open is not None:
            self._close()
        if self.kept >= MAX_CONTEXTS:
            return
        self.kept += 1
        before = list(self.ring)[:-1]  # the ring already holds the stop's own sample
        stop["_before"] = before
        self.open = (stop, [self.ring[-1]], stop["t"] + CONTEXT_S)

    def _close(self) -> None:
        assert self.open is not None
        stop, after, _ = self.open
        joints = stop["joints"]
        rows = _subsample(stop.pop("_before") + after, CONTEXT_EVERY_S)
        stop["context"] = [_context_row(d, joints) for d in rows]
        self.open = None

    def finish(self) -> None:
        if self.open is not None:
            self._close()


# -- one run --------------------------------------------------------------------------------


class _Watch:
    """One detector of a run and what the soak keeps of it: its false stops (with their
    context, if asked) and its trace."""

    def __init__(self, n: int, params: DetectorParams, spec: Any, context: bool = True) -> None:
        self.det = Detector(n, params)
        self.counter = StopCounter(REARM_S)
        self.trace = Trace(n, spec.trace_every_s)
        self.context = _ContextRecorder(spec.rate_hz) if context else None
        self._step = self.det.step_values

    def step(self, t: float, s: Any, request: bool) -> Decision:
        d = self._step(t, s.measured, s.feedforward, request, s.cycle_start)
        ctx = self.context
        if ctx is not None:
            ctx.push(d)
        if True in d.collision and self.counter.update(t, d.collision) and ctx is not None:
            ctx.start(self.counter.stops[-1])
        if not d.warming_up:
            self.trace.observe(d.residue, d.s_coll, d.motion)
        return d

    def record(self, t: float, d: Decision) -> None:
        """Close the trace interval at ``d`` (the learned Coll_ident from the detector's state)."""
        self.trace.record(t, d.coll_bias, [j.coll_ident for j in self.det.export_state().joints])

    def stops(self, limit: int | None = None) -> list[dict[str, Any]]:
        """The false stops as JSON (the context recorder's working keys left out)."""
        return [
            {k: v for k, v in st.items() if not k.startswith("_")}
            for st in self.counter.stops[:limit]
        ]

    def as_dict(self, limit: int | None = None) -> dict[str, Any]:
        """The result of this detector: false stops (the first ``limit``), state, trace."""
        return {
            "false_stops": self.counter.count,
            "stops": self.stops(limit),
            "final_state": self.det.export_state().as_dict(),
            "trace": self.trace.as_dict(),
        }


def run_one(spec: RunSpec, params: DetectorParams) -> dict[str, Any]:
    """Stream one run through both detectors; returns its JSON-ready result."""
    from vcs_edge.sim import Simulation

    wall0 = time.perf_counter()
    sim = Simulation.from_scenario(
        spec.scenario, seed=spec.seed, rate_hz=spec.rate_hz,
        payload_error_pct=spec.payload_error_pct, model_seed=spec.model_seed, arm=spec.arm,
    )
    thermal = sim.config.effects.thermal
    watches = {m: _Watch(sim.n_joints, params, spec) for m in MODES}
    basic, adaptive = watches["basic"], watches["adaptive"]
    drift: list[list[float]] = []
    contact_samples = 0
    request_t: float | None = None
    n_samples = round(spec.duration_s * spec.rate_hz)

    def result(sim_s: float, complete: bool) -> dict[str, Any]:
        modes = {m: {**w.as_dict(), "counters": asdict(w.det.counters)} for m, w in watches.items()}
        return {
            "spec": asdict(spec),
            "complete": complete,
            "sim_s": round(sim_s, 3),
            "wall_s": round(time.perf_counter() - wall0, 2),
            "request_t": request_t,
            "contact_samples": contact_samples,
            "drift": {"columns": ["t", "coulomb_factor", "viscous_factor"], "rows": drift},
            "modes": modes,
        }

    for s, request in samples_with_request(sim, n_samples, REQUEST_CYCLE):
        t = s.t
        if request:
            request_t = t
        db = basic.step(t, s, False)
        da = adaptive.step(t, s, request)
        if s.contact:
            contact_samples += 1  # the soak is collision-free: must stay 0
        if t >= basic.trace.next_t:
            basic.record(t, db)
            adaptive.record(t, da)
            drift.append([round(t, 3), *(round(f, 5) for f in thermal.factors(t))])
    for w in watches.values():
        assert w.context is not None
        w.context.finish()
    return result(n_samples / spec.rate_hz, complete=True)


# -- merging --------------------------------------------------------------------------------


def merge(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Totals over runs: false stops per mode (with run, time and joints) and simulated hours."""
    totals: dict[str, Any] = {}
    for mode in MODES:
        stops = [
            {"run": r["spec"]["run_id"], **{k: v for k, v in s.items() if k != "context"}}
            for r in runs
            for s in r["modes"][mode]["stops"]
        ]
        hours = sum(r["sim_s"] for r in runs) / 3600.0
        totals[mode] = {
            "false_stops": sum(r["modes"][mode]["false_stops"] for r in runs),
            "per_run": {r["spec"]["run_id"]: r["modes"][mode]["false_stops"] for r in runs},
            "per_hour": round(len(stops) / hours, 4) if hours > 0 else None,
            "stops": stops,
            "max_margin": _max_margin(runs, mode),
        }
    return {
        "sim_hours": round(sum(r["sim_s"] for r in runs) / 3600.0, 4),
        "runs": len(runs),
        "complete": all(r["complete"] for r in runs),
        "contact_samples": sum(r["contact_samples"] for r in runs),
        "modes": totals,
    }


def _max_margin(runs: Sequence[dict[str, Any]], mode: str) -> list[float] | None:
    """Per joint, the largest |R|/S_coll of all runs (1 = the threshold; > 1 is a trip)."""
    rows = [row for r in runs for row in r["modes"][mode]["trace"]["margin"]]
    if not rows:
        return None
    return [max(col) for col in zip(*rows, strict=True)]


# -- constant thresholds under drift ---------------------------------------------------------


def constant_thresholds(
    peak: Sequence[float], margins: Sequence[float] = CONST_MARGINS
) -> dict[str, list[float]]:
    """Per-joint constant thresholds commissioned on one stretch's peak |R| (after the
    detector's warm-up): ``zero_fa_threshold`` (just above the peak) × (1 + margin)."""
    import numpy as np

    from bench.metrics import zero_fa_threshold

    base = zero_fa_threshold([np.asarray(peak, dtype=float)])
    return {f"+{round(100 * m)}": [float(v) * (1.0 + m) for v in base] for m in margins}


def constant_from_trace(
    trace: dict[str, Any],
    commission_s: float = COMMISSION_S,
    margins: Sequence[float] = CONST_MARGINS,
) -> dict[str, Any]:
    """A constant threshold commissioned on the trace intervals of the first ``commission_s``
    (per-joint max of ``max_abs_r``) and tested on the later ones.

    The trace holds one max |R| per joint per interval, so this counts *intervals with a trip*,
    not stops: an interval with a trip holds at least one stop, a stop across an interval
    boundary shows in two. ``closest`` is the largest max|R|/threshold per joint afterwards.
    """
    every = float(trace["every_s"])
    rows = trace["max_abs_r"]
    ends = [round(float(t) / every) * every for t in trace["t"]]
    first = [r for r, e in zip(rows, ends, strict=True) if e <= commission_s + 1e-9]
    later = [(t, r) for t, r, e in zip(trace["t"], rows, ends, strict=True) if e > commission_s]
    if not first:
        raise ValueError(f"no trace interval ends within the first {commission_s} s")
    peak = [max(col) for col in zip(*first, strict=True)]
    out: dict[str, Any] = {"commission_s": commission_s, "peak": peak, "variants": {}}
    for name, thr in constant_thresholds(peak, margins).items():
        hits = [
            (t, [j + 1 for j, (v, th) in enumerate(zip(r, thr, strict=True)) if v > th])
            for t, r in later
        ]
        hits = [(t, js) for t, js in hits if js]
        closest = [max((r[j] / thr[j] for _, r in later), default=0.0) for j in range(len(thr))]
        out["variants"][name] = {
            "threshold": [round(v, 5) for v in thr],
            "intervals_tested": len(later),
            "intervals_with_trip": len(hits),
            "first_hits": [{"t_end": t, "joints": js} for t, js in hits[:5]],
            "closest": [round(v, 4) for v in closest],
        }
    return out


class ConstantMonitor:
    """A constant per-joint threshold on |R| and its false stops (the soak's counting): every
    sample after the detector's warm-up is tested, MOVING included (as ``bench.baselines``)."""

    def __init__(self, threshold: Sequence[float] | None, every_s: float) -> None:
        self.threshold = list(threshold) if threshold is not None else None
        self.counter = StopCounter(REARM_S)
        self.every_s = every_s
        self.trip_samples = 0
        """Samples with a trip on any joint (a persistent trip is one stop but many of these)."""
        self.margin: list[list[float]] = []
        self._m = [0.0] * (len(self.threshold) if self.threshold else 0)

    def set_threshold(self, threshold: Sequence[float]) -> None:
        self.threshold = list(threshold)
        self._m = [0.0] * len(self.threshold)

    def observe(self, t: float, residue: Sequence[float]) -> None:
        thr = self.threshold
        if thr is None:
            return
        m = self._m
        trip = None
        for j, th in enumerate(thr):
            r = residue[j]
            if r < 0.0:
                r = -r
            if r > m[j] * th:
                m[j] = r / th
            if r > th:
                self.trip_samples += 1 if trip is None else 0
                if trip is None:
                    trip = [False] * len(thr)
                trip[j] = True
        if trip is not None and self.counter.update(t, trip) and len(self.counter.stops) <= 20:
            stop = self.counter.stops[-1]
            stop["abs_r"] = [round(abs(residue[j - 1]), 4) for j in stop["first_joints"]]
            stop["threshold"] = [round(thr[j - 1], 4) for j in stop["first_joints"]]

    def record(self) -> None:
        """Close a trace interval (call with ``Trace.record``); before commissioning, nothing."""
        self.margin.append([round(v, 4) for v in self._m] if self.threshold else [])
        self._m = [0.0] * len(self._m)

    def as_dict(self) -> dict[str, Any]:
        stops = self.counter.stops
        return {
            "threshold": [round(v, 5) for v in self.threshold] if self.threshold else None,
            "false_stops": len(stops),
            "trip_samples": self.trip_samples,
            "stops": stops[:20],
            "margin": self.margin,
        }


# -- the "next morning" restart: commissioned warm, restarted cold ----------------------------


@dataclass(frozen=True, slots=True)
class RestartSpec:
    """One robot of the soak plan: phase A warm (learning, commissioning), phase B from cold."""

    run_id: str
    seed: int
    payload_error_pct: float
    model_seed: int
    warm_s: float
    cold_s: float
    rate_hz: float
    trace_every_s: float
    commission_s: float = COMMISSION_S
    warm_start_s: float = WARM_START_S
    seed_b: int = 0
    scenario: str = "soak"
    arm: str = "ns12"


def plan_restart(
    runs: int,
    warm_s: float,
    cold_s: float,
    rate_hz: float,
    trace_every_s: float,
    seed0: int = 1,
    commission_s: float = COMMISSION_S,
    arm: str = "ns12",
) -> list[RestartSpec]:
    """The soak's robots (``plan_runs``: payload ±10 %, model draws, noise seeds) for a restart."""
    return [
        RestartSpec(
            s.run_id, s.seed, s.payload_error_pct, s.model_seed, warm_s, cold_s, rate_hz,
            trace_every_s, commission_s=commission_s, seed_b=s.seed + B_SEED_OFFSET, arm=arm,
        )
        for s in plan_runs(1.0, runs, rate_hz, trace_every_s, seed0, arm)
    ]


def store_round_trip(state: DetectorState) -> DetectorState:
    """The daemon's way to disk and back: its ``StateStore`` saves the state as profile 0 and
    loads it again, as at a shutdown and the next start (no bound on the bias: bench's own)."""
    with tempfile.TemporaryDirectory(prefix="vcs-soak-") as tmp:
        store = StateStore(Path(tmp), "bench.soak", len(state.joints), math.inf)
        store.save(0, state, wall_time=0.0)
        return store.load(1).states[0]


RESTART_DETECTORS = ("restored", "basic", "relearned")
RESTART_CONSTANTS = ("const_warm+0", "const_warm+15", "const_cold+0", "const_cold+15")
RESTART_METHODS = RESTART_DETECTORS + RESTART_CONSTANTS


def run_restart(spec: RestartSpec, params: DetectorParams) -> dict[str, Any]:
    """Phase A warm then phase B cold for one robot; returns its JSON-ready result."""
    from vcs_edge.sim import Simulation

    wall0 = time.perf_counter()
    common: dict[str, Any] = {
        "rate_hz": spec.rate_hz,
        "payload_error_pct": spec.payload_error_pct,
        "model_seed": spec.model_seed,
        "arm": spec.arm,
    }
    # phase A: a warm robot, the adaptive detector learns at cycle 1, |R| commissions constants
    sim = Simulation.from_scenario(
        spec.scenario, seed=spec.seed, warm_start=spec.warm_start_s, **common
    )
    n = sim.n_joints
    warm = _Watch(n, params, spec, context=False)
    peak = [0.0] * n
    request_t: float | None = None
    for s, request in samples_with_request(sim, round(spec.warm_s * spec.rate_hz), REQUEST_CYCLE):
        if request:
            request_t = s.t
        d = warm.step(s.t, s, request)
        if not d.warming_up:
            peak = [max(p, abs(r)) for p, r in zip(peak, d.residue, strict=True)]
        if s.t >= warm.trace.next_t:
            warm.record(s.t, d)
    exported = warm.det.export_state()
    saved = store_round_trip(exported)
    warm_thr = constant_thresholds(peak)
    phase_a = {
        "sim_s": round(spec.warm_s, 3),
        "request_t": request_t,
        "false_stops": warm.counter.count,
        "stops": warm.counter.stops[:MAX_CONTEXTS],
        "peak_abs_r": [round(v, 5) for v in peak],
        "thresholds": {k: [round(v, 5) for v in thr] for k, thr in warm_thr.items()},
        "saved_state": saved.as_dict(),
        "round_trip_exact": saved == exported,
        "m_err_at_end": [round(v, 5) for v in d.m_err],
        "trace": warm.trace.as_dict(),
        "drift_factors_at_end": list(sim.config.effects.thermal.factors(spec.warm_s)),
    }

    # phase B: the next shift from cold
    sim = Simulation.from_scenario(spec.scenario, seed=spec.seed_b, warm_start=0.0, **common)
    thermal = sim.config.effects.thermal
    watches = {m: _Watch(n, params, spec) for m in RESTART_DETECTORS}
    watches["restored"].det.restore_state(saved)  # the daemon at start (core.py)
    consts = {f"const_warm{k}": ConstantMonitor(v, spec.trace_every_s) for k, v in warm_thr.items()}
    consts |= {f"const_cold{k}": ConstantMonitor(None, spec.trace_every_s) for k in warm_thr}
    cold_peak = [0.0] * n
    commissioned = False
    drift: list[list[float]] = []
    relearn_t: float | None = None
    const_list = list(consts.values())
    trace0 = watches["restored"].trace
    contact_samples = 0
    for s, at_request in samples_with_request(
        sim, round(spec.cold_s * spec.rate_hz), REQUEST_CYCLE
    ):
        t = s.t
        if at_request:
            relearn_t = t
        decisions = {m: w.step(t, s, m == "relearned" and at_request) for m, w in watches.items()}
        if s.contact:
            contact_samples += 1
        d = decisions["basic"]  # R is the same in every detector: one filter, the same input
        if not d.warming_up:
            residue = d.residue
            for c in const_list:
                c.observe(t, residue)
            if not commissioned:
                if t < spec.commission_s:
                    cold_peak = [max(p, abs(r)) for p, r in zip(cold_peak, residue, strict=True)]
                else:
                    commissioned = True
                    for k, thr in constant_thresholds(cold_peak).items():
                        consts[f"const_cold{k}"].set_threshold(thr)
        if t >= trace0.next_t:
            for m, w in watches.items():
                w.record(t, decisions[m])
            for c in const_list:
                c.record()
            drift.append(
                [
                    round(t, 3),
                    *(round(f, 5) for f in thermal.factors(t)),
                    *(round(v, 5) for v in decisions["restored"].m_err),
                ]
            )
    methods: dict[str, Any] = {}
    for m, w in watches.items():
        assert w.context is not None
        w.context.finish()
        trip_samples = sum(st["trips"] for st in w.counter.stops)
        methods[m] = {**w.as_dict(2 * MAX_CONTEXTS), "trip_samples": trip_samples}
    for name, c in consts.items():
        methods[name] = c.as_dict()
    methods["const_cold+0"]["commissioned_peak"] = [round(v, 5) for v in cold_peak]
    return {
        "spec": asdict(spec),
        "wall_s": round(time.perf_counter() - wall0, 2),
        "phase_a": phase_a,
        "phase_b": {
            "sim_s": round(spec.cold_s, 3),
            "relearn_request_t": relearn_t,
            "contact_samples": contact_samples,
            "drift": {
                "columns": ["t", "coulomb_factor", "viscous_factor"]
                + [f"restored_m_err_J{j + 1}" for j in range(n)],
                "rows": drift,
            },
            "methods": methods,
        },
    }


def _margin_rows(run: dict[str, Any], method: str) -> list[list[float]]:
    """Phase B's per-interval, per-joint closest approach of one method (detector or constant)."""
    b = run["phase_b"]["methods"][method]
    rows: list[list[float]] = b["trace"]["margin"] if "trace" in b else b["margin"]
    return rows


def _closest(run: dict[str, Any], method: str) -> tuple[list[float], list[float]]:
    """Phase B's closest approach per trace interval (max over joints) of one method."""
    t = run["phase_b"]["methods"]["basic"]["trace"]["t"]
    pts = [(tt, max(row)) for tt, row in zip(t, _margin_rows(run, method), strict=True) if row]
    return [p[0] for p in pts], [p[1] for p in pts]


def restart_summary_table(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per method: false stops per run and in total, and the closest approach per joint."""
    table: dict[str, Any] = {}
    for m in RESTART_METHODS:
        per_run = {r["spec"]["run_id"]: r["phase_b"]["methods"][m]["false_stops"] for r in runs}
        tested = {r["spec"]["run_id"]: [row for row in _margin_rows(r, m) if row] for r in runs}
        first = [
            {"run": r["spec"]["run_id"], "t": st["t"], "joints": st["first_joints"]}
            for r in runs
            for st in r["phase_b"]["methods"][m]["stops"][:3]
        ]
        table[m] = {
            "false_stops": sum(per_run.values()),
            "trip_samples": sum(r["phase_b"]["methods"][m]["trip_samples"] for r in runs),
            "intervals_with_trip": {k: sum(max(row) > 1.0 for row in v) for k, v in tested.items()},
            "intervals": {k: len(v) for k, v in tested.items()},
            "per_run": per_run,
            "closest_per_run": {
                k: [max(col) for col in zip(*v, strict=True)] if v else None
                for k, v in tested.items()
            },
            "first_stops": first,
        }
    return table


def plot_restart(result: dict[str, Any], png: Path) -> None:
    """One panel per robot: phase B's closest approach (max over joints, per trace interval)."""
    plt = pyplot()

    runs = result["runs"]
    cols = 2 if len(runs) > 1 else 1
    rows_n = math.ceil(len(runs) / cols)
    fig, axes = plt.subplots(
        rows_n, cols, figsize=(6.4 * cols, 3.6 * rows_n), sharex=True, sharey=True, squeeze=False
    )
    style = {
        "restored": ("C3", "-", 1.6),
        "basic": ("C0", "-", 1.2),
        "relearned": ("C2", "-", 1.2),
        "const_warm+0": ("C1", "--", 1.1),
        "const_warm+15": ("C4", "--", 1.1),
        "const_cold+0": ("0.4", ":", 1.1),
        "const_cold+15": ("0.6", ":", 1.1),
    }
    for ax, run in zip(axes.flat, runs, strict=False):
        for m in RESTART_METHODS:
            t, y = _closest(run, m)
            c, ls, lw = style[m]
            n_stops = run["phase_b"]["methods"][m]["false_stops"]
            ax.plot([v / 60 for v in t], y, color=c, ls=ls, lw=lw, label=f"{m} ({n_stops} stops)")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_yscale("log")
        sp = run["spec"]
        ax.set_title(
            f"{sp['run_id']}: payload {sp['payload_error_pct']:+g} %, model {sp['model_seed']}, "
            f"seeds {sp['seed']}/{sp['seed_b']}",
            fontsize=9,
        )
        ax.grid(alpha=0.3, which="both")
        ax.tick_params(labelsize=8)
        ax.legend(fontsize=7, ncol=2, loc="lower right")
    for ax in axes[-1]:
        ax.set_xlabel("phase B (cold restart) time, min", fontsize=9)
    for ax in axes[:, 0]:
        ax.set_ylabel("max over joints of |R|/threshold", fontsize=9)
    for ax in list(axes.flat)[len(runs) :]:
        ax.set_visible(False)
    fig.suptitle(
        f"next-morning restart: commissioned on {result['warm_s'] / 60:g} min warm, then "
        f"{result['cold_s'] / 60:g} min from cold; closest approach per "
        f"{runs[0]['spec']['trace_every_s']:g} s (1 = trip; const_cold from "
        f"{runs[0]['spec']['commission_s'] / 60:g} min on)",
        fontsize=10,
    )
    save_figure(fig, png, 110)


def _restart_summary(result: dict[str, Any]) -> str:
    lines = [
        f"restart-cold: {len(result['runs'])} robots, A {result['warm_s']:g} s warm, B "
        f"{result['cold_s']:g} s cold at {result['rate_hz']:g} Hz, wall {result['wall_s']:.0f} s"
    ]
    for run in result["runs"]:
        a = run["phase_a"]
        bias = ", ".join(f"{j['coll_bias']:.3f}" for j in a["saved_state"]["joints"])
        lines.append(
            f"  {run['spec']['run_id']} A: stops {a['false_stops']}, saved Coll_bias [{bias}], "
            f"round trip exact {a['round_trip_exact']}"
        )
    for m, row in result["table"].items():
        first = "; ".join(f"{s['run']} {s['t']:.1f}s J{s['joints']}" for s in row["first_stops"])
        lines.append(
            f"  {m:14s} B false stops {row['false_stops']:4d} {row['per_run']}, trip samples "
            f"{row['trip_samples']}, intervals with a trip {row['intervals_with_trip']}: {first}"
        )
    cs = result.get("cold_soak_constant")
    if cs:
        for rid, v in cs["runs"].items():
            parts = [
                f"{k}: {x['intervals_with_trip']}/{x['intervals_tested']}"
                for k, x in v["variants"].items()
            ]
            lines.append(f"  soak {rid} const commissioned 0-10 min cold: {', '.join(parts)}")
    return "\n".join(lines)


def main_restart(args: argparse.Namespace, params: DetectorParams, command: str) -> int:
    if args.quick:
        # A: warm-up, request at 3 s, learning to 12 s, 3 s adapting; B: 15 s, constants at 5 s
        specs = plan_restart(
            2, 15.0, 15.0, args.rate, 1.0, args.seed, commission_s=5.0, arm=args.robot
        )
    else:
        specs = plan_restart(
            args.runs,
            60.0 * args.warm_min,
            60.0 * args.cold_min,
            args.rate,
            args.trace_every,
            args.seed,
            arm=args.robot,
        )
    started, wall0 = utc_now(), time.perf_counter()
    runs = fan_out(run_restart, [(s, params) for s in specs], args.workers)
    result: dict[str, Any] = {
        **_head(args, command, started, time.perf_counter() - wall0),
        "warm_s": specs[0].warm_s,
        "cold_s": specs[0].cold_s,
        "warm_start_s": specs[0].warm_start_s,
        **_tail(args, params),
        "seeds": {s.run_id: {"a": s.seed, "b": s.seed_b, "model": s.model_seed} for s in specs},
        "table": restart_summary_table(runs),
        "runs": runs,
    }
    soak_file = args.soak_result
    if soak_file is not None and soak_file.exists():
        soak = json.loads(soak_file.read_text())
        result["cold_soak_constant"] = {
            "source": str(soak_file),
            "runs": {
                r["spec"]["run_id"]: constant_from_trace(r["modes"]["basic"]["trace"])
                for r in soak["runs"]
            },
        }
    print(_restart_summary(result))
    out = args.out if args.out is not None or args.quick else named(RESTART_OUT, args.robot)
    plot_dir = args.plot_dir if args.plot_dir is not None or args.quick else IMG_RESTART.parent
    if out is not None:
        write_json(out, result, compact=True)
        print(f"wrote {out}")
    if plot_dir is not None:
        img = named(IMG_RESTART, args.robot).name
        plot_restart(result, plot_dir / img)
        print(f"wrote {plot_dir / img}")
    bad = sum(r["phase_b"]["contact_samples"] for r in runs)
    if bad:
        print(f"error: {bad} contact samples in a collision-free restart", file=sys.stderr)
        return 1
    return 0


# -- output ---------------------------------------------------------------------------------


def _head(args: argparse.Namespace, command: str, started: Any, wall: float) -> dict[str, Any]:
    """The result's first keys, the soak's and the restart's alike."""
    return {
        **run_metadata(command, started, wall),
        "workers": args.workers,
        "rate_hz": args.rate,
        "rearm_s": REARM_S,
        "request_cycle": REQUEST_CYCLE,
    }


def _tail(args: argparse.Namespace, params: DetectorParams) -> dict[str, Any]:
    return {
        "arm": args.robot,
        "detector_config": str(args.config),
        "detector_params": params.as_dict(),
    }


def _run_panel(ax: Any, run: dict[str, Any], mode: str) -> None:
    """A soak panel's common parts: the mode's false stops (red), the run as title, a grid."""
    for stop in run["modes"][mode]["stops"]:
        ax.axvline(stop["t"] / 3600.0, color="r", lw=0.6, alpha=0.6)
    spec = run["spec"]
    ax.set_title(
        f"{mode}, {spec['run_id']}: payload {spec['payload_error_pct']:+g} %, "
        f"model {spec['model_seed']}, seed {spec['seed']}",
        fontsize=8,
    )
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)


def plot(result: dict[str, Any], bias_png: Path, margin_png: Path) -> None:
    """Two figures, one column per run: the adaptive Coll_bias (applied, solid; the learned
    Coll_ident, dashed; the friction warm-up, grey) and, per mode, the closest approach."""
    plt = pyplot()

    runs = result["runs"]
    n = len(runs)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    hours_total = result["merged"]["sim_hours"]

    fig, axes = plt.subplots(1, n, figsize=(3.8 * n, 3.4), sharey=True, squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        tr = run["modes"]["adaptive"]["trace"]
        hours = [t / 3600.0 for t in tr["t"]]
        for j, ys in enumerate(zip(*tr["coll_bias"], strict=True)):
            ax.plot(hours, ys, lw=1.0, color=colors[j % len(colors)], label=f"J{j + 1}")
        for j, ys in enumerate(zip(*tr["coll_ident"], strict=True)):
            ax.plot(hours, ys, lw=0.8, ls="--", color=colors[j % len(colors)])
        _run_panel(ax, run, "adaptive")
        twin = ax.twinx()
        rows = run["drift"]["rows"]
        twin.plot([r[0] / 3600.0 for r in rows], [r[1] for r in rows], color="0.6", lw=0.8)
        twin.set_ylim(0.8, 1.01)
        twin.tick_params(labelsize=7, colors="0.5")
        ax.set_xlabel("simulated time (h)", fontsize=8)
    axes[0][0].set_ylabel("A (solid: applied Coll_bias, dashed: Coll_ident)", fontsize=8)
    axes[0][0].legend(fontsize=7, ncol=3)
    fig.suptitle(
        f"soak, {hours_total:g} h: adaptive Coll_bias per joint (red: false stops; grey, right "
        "axis: Coulomb friction factor of the warm-up)",
        fontsize=9,
    )
    save_figure(fig, bias_png, 110)

    fig, axes = plt.subplots(
        len(MODES),
        n,
        figsize=(3.8 * n, 3.0 * len(MODES)),
        sharex=True,
        sharey=True,
        squeeze=False,
    )
    for col, run in enumerate(runs):
        for row, mode in enumerate(MODES):
            ax = axes[row][col]
            tr = run["modes"][mode]["trace"]
            hours = [t / 3600.0 for t in tr["t"]]
            for j, ys in enumerate(zip(*tr["margin"], strict=True)):
                ax.plot(hours, ys, lw=0.8, color=colors[j % len(colors)], label=f"J{j + 1}")
            ax.axhline(1.0, color="k", lw=0.8, ls="--")
            _run_panel(ax, run, mode)
            if col == 0:
                ax.set_ylabel(f"{mode}: max |R|/S_coll", fontsize=8)
            if row == len(MODES) - 1:
                ax.set_xlabel("simulated time (h)", fontsize=8)
    axes[0][0].legend(fontsize=7, ncol=3)
    fig.suptitle(
        f"soak, {hours_total:g} h: closest approach to a trip per "
        f"{runs[0]['spec']['trace_every_s']:g} s interval (1 = threshold; red: false stops)",
        fontsize=9,
    )
    save_figure(fig, margin_png, 110)


def _summary(result: dict[str, Any]) -> str:
    m = result["merged"]
    lines = [
        f"soak: {m['sim_hours']:g} simulated hours in {len(result['runs'])} runs at "
        f"{result['rate_hz']:g} Hz, wall {result['wall_s']:.0f} s on {result['workers']} "
        f"worker(s); contact samples {m['contact_samples']}"
    ]
    for mode in MODES:
        mm = m["modes"][mode]
        margin = ", ".join(f"{v:.2f}" for v in mm["max_margin"] or [])
        lines.append(
            f"  {mode:8s} false stops {mm['false_stops']:3d} (per run {mm['per_run']}); "
            f"max |R|/S_coll per joint [{margin}]"
        )
        for s in mm["stops"][:10]:
            lines.append(f"      {s['run']} t={s['t']:.3f} s joints {s['joints']}")
    for run in result["runs"]:
        trace = run["modes"]["adaptive"]["trace"]["coll_bias"]
        bias = ", ".join(f"{v:.3f}" for v in (trace[-1] if trace else []))
        lines.append(f"  {run['spec']['run_id']}: adaptive applied Coll_bias at the end [{bias}] A")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = simulation_parser("bench.soak", __doc__, OUT)
    parser.add_argument("--hours", type=float, default=10.0, help="simulated hours in total")
    parser.add_argument("--runs", type=int, default=4, help="independent runs (cold starts)")
    parser.add_argument("--trace-every", type=float, default=30.0, help="trace period, s")
    parser.add_argument("--seed", type=int, default=1, help="noise seed of the first run")
    parser.add_argument(
        "--robot",
        default="ns12",
        help="simulated arm: ns12 (default), puma560 or cobot6 (the real-calibrated cobot); "
        "another arm's results and figures carry its name",
    )
    parser.add_argument(
        "--plot-dir", type=Path, default=None, help="directory of the figures (full: docs/img)"
    )
    parser.add_argument(
        "--replot", type=Path, default=None, help="only redraw the figures from this result JSON"
    )
    parser.add_argument(
        "--restart-cold",
        action="store_true",
        help=f"the next-morning restart instead of the soak (full: {RESTART_OUT})",
    )
    parser.add_argument("--warm-min", type=float, default=10.0, help="restart: phase A, min")
    parser.add_argument("--cold-min", type=float, default=60.0, help="restart: phase B, min")
    parser.add_argument(
        "--soak-result",
        type=Path,
        default=OUT,
        help="restart: the soak result whose traces test a cold-commissioned constant",
    )
    args = parser.parse_args(argv)
    from vcs_edge.sim.arms import arm_spec

    args.robot = arm_spec(args.robot).name  # a one-line ConfigError for an unknown arm
    if args.robot != "ns12" and args.soak_result == OUT:
        args.soak_result = named(OUT, args.robot)
    command = command_line("bench.soak", argv)

    if args.replot is not None:
        done = json.loads(args.replot.read_text())
        plot_dir = args.plot_dir or IMG_BIAS.parent
        plot(done, plot_dir / IMG_BIAS.name, plot_dir / IMG_MARGIN.name)
        print(_summary(done))
        return 0

    from vcs_edge.config import load_config

    params = load_config(args.config).detector
    if args.restart_cold:
        return main_restart(args, params, command)
    if args.quick:
        # 2 runs of 27 s: warm-up, the request at 3 s, 3 learning cycles, 3 adapting cycles
        specs = plan_runs(2 * 27.0 / 3600.0, 2, args.rate, 5.0, args.seed, args.robot)
    else:
        specs = plan_runs(args.hours, args.runs, args.rate, args.trace_every, args.seed, args.robot)
    out = args.out if args.out is not None or args.quick else named(OUT, args.robot)
    plot_dir = args.plot_dir if args.plot_dir is not None or args.quick else IMG_BIAS.parent
    img_bias, img_margin = named(IMG_BIAS, args.robot).name, named(IMG_MARGIN, args.robot).name
    started, wall0 = utc_now(), time.perf_counter()
    runs = fan_out(run_one, [(s, params) for s in specs], args.workers)
    wall = time.perf_counter() - wall0

    result: dict[str, Any] = {
        **_head(args, command, started, wall),
        **_tail(args, params),
        "seeds": [s.seed for s in specs],
        "merged": merge(runs),
        "runs": runs,
    }
    print(_summary(result))
    if out is not None:
        write_json(out, result, compact=True)
        print(f"wrote {out}")
    if plot_dir is not None:
        plot(result, plot_dir / img_bias, plot_dir / img_margin)
        print(f"wrote {plot_dir / img_bias}, {plot_dir / img_margin}")
    bad = result["merged"]["contact_samples"]
    if bad:
        print(f"error: {bad} contact samples in a collision-free soak", file=sys.stderr)
        return 1
    if args.quick:
        # CI covers the restart too: a short one, written nowhere
        quick = argparse.Namespace(**{**vars(args), "out": None, "plot_dir": None})
        return main_restart(quick, params, command + " (restart part)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
