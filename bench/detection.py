"""Detection quality on the simulator: the paper's Tables 1–4 and the model-based baselines.

    python -m bench.detection [--quick] [--robot ARM] [--seeds N] [--rate HZ] [--workers N]
                              [--json PATH] [--img-dir DIR] [--no-cache] [--no-plots]
                              [--fixed-model]

Every collision scenario (Table 1: top→bottom and left→right at EOS and NR; Tables 3–4: the
materials) is simulated once per seed **open-loop** (the robot never stops) and cached; every
method then runs on exactly those samples. Seed i is sensor-noise seed i *and* controller-model
seed 1 + i, i.e. a different robot (``--fixed-model``: the default robot for every seed, whose
runs then differ by sensor noise only, which does not move the physics).

* ``basic``: the detector with the constant Coll_bias0 (no adaptation request);
* ``adaptive``: the detector with an adaptation request at t = 0, a cycle start, so that it
  learns the three collision-free cycles before the obstacle appears (§4, §6);
* ``constant``: a constant per-joint threshold on the detector's |R| (eq. 1);
* ``momentum``: the generalised-momentum residual observer of De Luca et al. (§1.1 of the
  paper, ``bench.baselines.momentum``) on the controller's imperfect model and the simulator's
  q, q̇, with a constant per-joint threshold.

The detector keeps its defaults. The baselines' thresholds are, per robot, program and joint,
the smallest with no trip on the program's collision-free run of that robot (10 cycles) *and* on
every collision run of that robot and program before its contact: zero false alarms on all
collision-free data, in-sample (the most favourable tuning). ``:free-tuned`` uses the
collision-free runs only (the stretches before contact are then a held-out false-alarm check),
``:free+margin`` those thresholds + ``FREE_MARGIN``.

From the open-loop run: detection time = stop − first contact for the first trip (the stop takes
effect one period after the flagged sample; ``bench.metrics``), a miss if no trip within
``Plan.window_s`` (0.5 s), and the axes that trip within 100 ms (Table 2). Then, for each method
that detects, the run is **re-simulated closed-loop** with the stop requested at that sample (cat-0
stop): the simulator's own ``detection_time`` must match, its samples before the stop must equal
the cached ones, and it gives the contact force at the stop and the peak force.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench import metrics
from bench.baselines import momentum
from bench.common import ROOT, cached_json, fan_out, git_commit, machine, named, new_figure
from vcs_edge.detector import DEFAULT, BatchResult, Detector, DetectorParams

CACHE_DIR = ROOT / "bench" / ".cache" / "detection"
RESULTS = ROOT / "bench" / "results" / "detection.json"
IMG_DIR = ROOT / "docs" / "img"

TABLE1 = (
    "paper-top-bottom-eos",
    "paper-top-bottom-nr",
    "paper-left-right-eos",
    "paper-left-right-nr",
)
MATERIALS = ("paper-materials-cardboard", "paper-materials-polystyrene", "paper-materials-foam")
METHODS = ("constant", "momentum", "basic", "adaptive")
K_O_HEADLINE = 2.0 * math.pi * 15.0  # 1/s: the observer's bandwidth = the detector's 15 Hz filter
K_O_SWEEP = (10.0, 25.0, 50.0, K_O_HEADLINE, 200.0)
# A margin on the free-run thresholds: the variant ':free+margin' shows what a threshold that
# generalises to the held-out stretches costs (the needed margin was 12–14 % at 1 kHz, so 15 %).
FREE_MARGIN = 0.15
MODEL_SEED0 = 1  # the simulator's default robot (ModelError.seed) is seed index 0's

# The paper's figures (Indri et al. 2017, Tables 1–4), for the comparison in the report.
PAPER: dict[str, dict[str, Any]] = {
    "table1": {  # DT adaptive (s), DT basic (s), average reduction (%)
        "paper-top-bottom-eos": (0.026, 0.106, 75.5),
        "paper-top-bottom-nr": (0.024, 0.186, 87.1),
        "paper-left-right-eos": (0.010, 0.044, 77.3),
        "paper-left-right-nr": (0.010, 0.046, 78.3),
    },
    "table2": {  # axes 1..6 that detect: basic, adaptive
        "paper-top-bottom-eos": ("010000", "011111"),
        "paper-top-bottom-nr": ("000011", "011011"),
        "paper-left-right-eos": ("100000", "101111"),
        "paper-left-right-nr": ("100100", "111111"),
    },
    "table3": {  # DT adaptive (s)
        "paper-materials-cardboard": 0.036,
        "paper-materials-polystyrene": 0.022,
        "paper-materials-foam": 0.076,
    },
    "table4": {  # axes 1..6 that detect, adaptive
        "paper-materials-cardboard": "111111",
        "paper-materials-polystyrene": "111111",
        "paper-materials-foam": "011111",
    },
}


@dataclass(frozen=True)
class Plan:
    """What one benchmark run covers."""

    rate_hz: float = 1000.0
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    free_seeds: tuple[int, ...] = (100, 101, 102, 103, 104)
    table1: tuple[str, ...] = TABLE1
    materials: tuple[str, ...] = MATERIALS
    collision_s: float = 12.0  # 4 cycles: three to learn, the collision in the fourth
    free_s: float = 30.0  # 10 cycles: the set at 9 s, then 21 s of adapted operation
    window_s: float = 0.5  # a trip later than this after the first contact is a miss
    axes_window_s: float = 0.1  # Table 2: axes whose stop would fall within this
    warmup_s: float = 0.5  # no test before this, for every method (Remark 2)
    after_stop_s: float = 0.5  # closed-loop re-runs continue this long after the stop
    k_o: float = K_O_HEADLINE
    k_o_sweep: tuple[float, ...] = K_O_SWEEP
    closed_loop: bool = True
    vary_model: bool = True  # seed i is also robot i: the controller model's error draw
    params: DetectorParams = field(default=DEFAULT)
    arm: str = "ns12"  # the simulated arm (vcs_edge.sim.arms): ns12, puma560, cobot6

    @property
    def scenarios(self) -> tuple[str, ...]:
        return self.table1 + self.materials

    def robot(self, i: int) -> int | None:
        """The controller model's error seed of seed index i (None: the simulator's default)."""
        return MODEL_SEED0 + i if self.vary_model else None

    def collision_spec(self, scenario: str, i: int) -> RunSpec:
        return RunSpec(
            scenario, self.seeds[i], self.rate_hz, self.collision_s, True, self.robot(i), self.arm
        )

    def free_spec(self, scenario: str, i: int) -> RunSpec:
        return RunSpec(
            scenario, self.free_seeds[i], self.rate_hz, self.free_s, False, self.robot(i), self.arm
        )


QUICK = Plan(
    rate_hz=250.0,
    seeds=(0,),
    free_seeds=(100,),
    table1=("paper-top-bottom-nr",),
    materials=("paper-materials-foam",),
    collision_s=10.5,
    free_s=12.0,
    k_o_sweep=(25.0, K_O_HEADLINE),
)


# -- simulated runs and their cache ---------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    scenario: str
    seed: int
    rate_hz: float
    duration_s: float
    collision: bool
    model_seed: int | None = None  # the controller model's error draw (None: default)
    arm: str = "ns12"

    def overrides(self) -> dict[str, Any]:
        out: dict[str, Any] = {} if self.collision else {"collision": False}
        if self.model_seed is not None:
            out["model_seed"] = self.model_seed
        if self.arm != "ns12":
            out["arm"] = self.arm
        return out

    def config(self) -> Any:
        from vcs_edge.sim import build_config

        return build_config(self.scenario, seed=self.seed, rate_hz=self.rate_hz, **self.overrides())

    def key(self) -> str:
        """Content key: the full simulator configuration, the duration and the simulator code,
        so equal runs under two names (cardboard = top→bottom NR) share one cache entry."""
        text = f"{self.config()!r}|{self.duration_s}|{_sim_digest()}"
        return hashlib.sha256(text.encode()).hexdigest()[:20]


def robot_program(spec: RunSpec) -> str:
    """Program and robot: what a per-installation threshold is tuned for."""
    return f"{program_key(spec.scenario, spec.rate_hz, spec.arm)}/robot{spec.model_seed}"


def program_key(scenario: str, rate_hz: float, arm: str = "ns12") -> str:
    """The collision-free program a scenario runs (its twin without the obstacle)."""
    from vcs_edge.sim import build_config

    cfg = build_config(scenario, rate_hz=rate_hz, collision=False, arm=arm)
    return hashlib.sha256(repr(cfg.program).encode()).hexdigest()[:12] + f"@{cfg.arm}"


_SIM_DIGEST: str | None = None


def _sim_digest() -> str:
    global _SIM_DIGEST
    if _SIM_DIGEST is None:
        h = hashlib.sha256()
        sim_dir = ROOT / "vcs_edge" / "sim"
        for path in sorted(sim_dir.rglob("*")):
            if path.suffix in (".py", ".xml"):
                h.update(path.name.encode())
                h.update(path.read_bytes())
        _SIM_DIGEST = h.hexdigest()[:12]
    return _SIM_DIGEST


@dataclass
class RunData:
    t: np.ndarray[Any, Any]
    measured: np.ndarray[Any, Any]
    feedforward: np.ndarray[Any, Any]
    cycle_start: np.ndarray[Any, Any]
    contact_force: np.ndarray[Any, Any]
    q: np.ndarray[Any, Any]
    qd: np.ndarray[Any, Any]
    first_contact_t: float | None
    first_contact_sample: int | None
    peak_force: float
    idm_check_a: float  # |I_DM(rebuilt controller model) − recorded I_DM|, A


ARRAYS = ("t", "measured", "feedforward", "cycle_start", "contact_force", "q", "qd")


def simulate(spec: RunSpec, cache: bool = True) -> RunData:
    """The open-loop run of ``spec`` (from the cache if there; None stored as NaN or -1)."""
    path = CACHE_DIR / f"{spec.key()}.npz"
    if cache and path.is_file():
        with np.load(path) as z:
            fc_t, fc_k = float(z["first_contact_t"]), int(z["first_contact_sample"])
            return RunData(
                **{k: z[k] for k in ARRAYS},
                first_contact_t=None if math.isnan(fc_t) else fc_t,
                first_contact_sample=None if fc_k < 0 else fc_k,
                peak_force=float(z["peak_force"]),
                idm_check_a=float(z["idm_check_a"]),
            )
    from vcs_edge.sim import Simulation

    sim = Simulation(spec.config())
    rows = [sim.step() for _ in range(round(spec.duration_s * spec.rate_hz))]
    res = sim.result
    data = RunData(
        **{k: np.array([getattr(s, k) for s in rows]) for k in ARRAYS},
        first_contact_t=res.first_contact_t,
        first_contact_sample=res.first_contact_sample,
        peak_force=res.peak_force,
        idm_check_a=_idm_check(sim, rows),
    )
    data.cycle_start = data.cycle_start.astype(bool)
    if cache:
        CACHE_DIR.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        fc_t, fc_k = data.first_contact_t, data.first_contact_sample
        np.savez_compressed(
            tmp,
            **{k: getattr(data, k) for k in ARRAYS},
            first_contact_t=np.nan if fc_t is None else fc_t,
            first_contact_sample=-1 if fc_k is None else fc_k,
            peak_force=data.peak_force,
            idm_check_a=data.idm_check_a,
        )
        os.replace(tmp, path)
    return data


def _idm_check(sim: Any, rows: Sequence[Any]) -> float:
    """The observer's rebuilt controller model must give the recorded I_DM (first cycle)."""
    ref = sim.reference
    k = np.arange(0, min(ref.n_samples, len(rows)), max(1, ref.n_samples // 60))
    idm = np.array([rows[j].feedforward for j in k])
    cm = momentum.controller_model(sim.config)
    return momentum.check_against_feedforward(cm, ref.q[k], ref.qd[k], ref.qdd[k], idm)


# -- the methods on one run ----------------------------------------------------------------------


def run_detector(data: RunData, params: DetectorParams, adaptive: bool) -> BatchResult:
    """Basic (no request) or adaptive (AdaptReq at the first sample, a cycle start)."""
    req = np.zeros(len(data.t), dtype=bool)
    if adaptive:
        starts = np.flatnonzero(data.cycle_start)
        req[starts[0] if len(starts) else 0] = True
    det = Detector(data.measured.shape[1], params)
    return det.run_batch(data.t, data.measured, data.feedforward, req, data.cycle_start)


def detector_modes(data: RunData, params: DetectorParams) -> dict[str, BatchResult]:
    """The detector's basic and adaptive runs (their residue R is the same: one filter)."""
    return {mode: run_detector(data, params, mode == "adaptive") for mode in ("basic", "adaptive")}


def baseline_signals(
    spec: RunSpec, data: RunData, plan: Plan, residue: np.ndarray[Any, Any]
) -> dict[str, np.ndarray[Any, Any]]:
    """|signal| (N, n) in A of each threshold baseline: 'constant' (on the detector's R,
    ``residue``) and 'momentum@K_O'."""
    out = {"constant": np.abs(residue)}
    cm = momentum.controller_model(spec.config())
    terms = momentum.observer_terms(
        momentum.MujocoDynamics(cm.model), data.q, data.qd, data.measured * cm.k_torque, cm.friction
    )
    for k_o in sorted({plan.k_o, *plan.k_o_sweep}):
        r = momentum.aligned(momentum.residual(data.t, terms, k_o))
        out[_momentum_name(k_o)] = np.abs(r / cm.k_torque)  # in A, like R
    return out


def _momentum_name(k_o: float) -> str:
    return f"momentum@{k_o:.1f}"


def evaluate_free(job: tuple[RunSpec, Plan, bool]) -> dict[str, Any]:
    """A collision-free run: the detector's false alarms and the baselines' peaks (to tune)."""
    spec, plan, cache = job
    t0 = time.perf_counter()
    data = simulate(spec, cache)
    out: dict[str, Any] = {"spec": asdict(spec), "key": spec.key(), "idm_check_a": data.idm_check_a}
    runs = detector_modes(data, plan.params)
    for mode, res in runs.items():
        fa = metrics.false_alarm_events(
            data.t, np.asarray(res.collision.any(axis=1), dtype=bool), plan.warmup_s
        )
        out[mode] = {
            "false_alarms": len(fa),
            "fa_times": fa[:5],
            "final_bias": res.coll_bias[-1].round(3).tolist(),
            # Coll_ident = S_ident − m̂err (eq. 12): what the bias block learned, before the
            # floor of D8 (the applied bias is max(Coll_ident, floor) after the set)
            "coll_ident": (res.s_ident[-1] - res.m_err[-1]).round(3).tolist(),
        }
    out["peaks"] = {
        name: metrics.peak_after(data.t, sig, plan.warmup_s).tolist()
        for name, sig in baseline_signals(spec, data, plan, runs["basic"].residue).items()
    }
    out["seconds"] = float(data.t[-1] - plan.warmup_s)
    out["wall_s"] = time.perf_counter() - t0
    return out


def evaluate_collision(job: tuple[RunSpec, Plan, bool]) -> dict[str, Any]:
    """A collision run: the detector's scores, and the baselines' signals to threshold later.

    The baselines' thresholds depend on every collision-free stretch (see :func:`evaluate`), so
    this returns, per baseline, the per-joint peak before the contact and |signal| over the
    detection window only.
    """
    spec, plan, cache = job
    t0 = time.perf_counter()
    data = simulate(spec, cache)
    k0, t_fc = data.first_contact_sample, data.first_contact_t
    out: dict[str, Any] = {
        "spec": asdict(spec),
        "key": spec.key(),
        "first_contact_t": t_fc,
        "first_contact_sample": k0,
        "idm_check_a": data.idm_check_a,
        "methods": {},
    }
    if k0 is None or t_fc is None:
        raise RuntimeError(f"{spec}: no contact in the run")
    period = 1.0 / spec.rate_hz
    k_end = min(len(data.t), k0 + round(plan.window_s * spec.rate_hz) + 2)
    out["t_seg"] = data.t[k0:k_end]
    out["force_seg"] = data.contact_force[k0:k_end]
    runs = detector_modes(data, plan.params)
    for mode, res in runs.items():
        out["methods"][mode] = score(
            data.t, res.collision, t_fc, k0, period, plan, data.contact_force
        )
    out["baselines"] = {
        name: {
            "pre_peak": metrics.peak_after(data.t, sig, plan.warmup_s, stop=k0),
            "seg": sig[k0:k_end],
        }
        for name, sig in baseline_signals(spec, data, plan, runs["basic"].residue).items()
    }
    out["wall_s"] = time.perf_counter() - t0
    return out


def score(
    t: np.ndarray[Any, Any],
    trips: np.ndarray[Any, Any],
    t_fc: float,
    k0: int,
    period: float,
    plan: Plan,
    force: np.ndarray[Any, Any],
    offset: int = 0,
) -> dict[str, Any]:
    """``metrics.detect`` as a JSON row; ``offset`` maps a window segment to run indices."""
    d = metrics.detect(
        t,
        trips,
        t_fc,
        k0,
        period=period,
        window_s=plan.window_s,
        axes_window_s=plan.axes_window_s,
        warmup_s=plan.warmup_s,
    )
    row = d.as_dict()
    if d.trip_sample is not None:
        row["force_at_trip_N"] = float(force[d.trip_sample])
        row["trip_sample"] = d.trip_sample + offset
    return row


def score_baseline(
    run: dict[str, Any], name: str, thr: np.ndarray[Any, Any], plan: Plan
) -> dict[str, Any]:
    """A baseline's row on one collision run, from its window segment and pre-contact peak."""
    b = run["baselines"][name]
    period = 1.0 / run["spec"]["rate_hz"]
    trips = b["seg"] > thr[None, :]
    k0 = run["first_contact_sample"]
    row = score(
        run["t_seg"], trips, run["first_contact_t"], 0, period, plan, run["force_seg"], offset=k0
    )
    # a trip before the contact: the peak of |signal| before it exceeds the threshold
    row["false_alarm_t"] = None if not np.any(b["pre_peak"] > thr) else -1.0
    return row


def closed_loop_job(job: tuple[RunSpec, int, Plan, bool]) -> dict[str, Any]:
    """Re-simulate with the stop requested at the trip sample, as an online monitor would."""
    spec, k, plan, cache = job
    data = simulate(spec, cache)
    path = CACHE_DIR / f"{spec.key()}-stop{k}-{plan.after_stop_s}.json"
    out: dict[str, Any] = cached_json(path, lambda: _closed_loop(spec, data, k, plan), cache)
    return out


def _closed_loop(spec: RunSpec, data: RunData, trip_sample: int, plan: Plan) -> dict[str, Any]:
    from vcs_edge.sim import Simulation

    sim = Simulation(spec.config())
    n = min(trip_sample + 1 + round(plan.after_stop_s * spec.rate_hz), 10**9)
    worst = 0.0
    for k in range(n):
        s = sim.step()
        if k <= trip_sample:  # before the stop the closed loop must see the cached samples
            worst = max(worst, float(np.max(np.abs(np.asarray(s.measured) - data.measured[k]))))
        if k == trip_sample:
            sim.request_stop("bench")
    res = sim.result
    return {
        "detection_time_s": res.detection_time,
        "force_at_stop_N": res.force_at_stop,
        "peak_force_N": res.peak_force,
        "pre_stop_max_diff_a": worst,
    }


# -- orchestration --------------------------------------------------------------------------------


def evaluate(plan: Plan, workers: int = 2, cache: bool = True) -> dict[str, Any]:
    """The whole benchmark; returns the report (JSON-ready)."""
    t_start = time.perf_counter()
    programs = {name: program_key(name, plan.rate_hz, plan.arm) for name in plan.scenarios}
    # one collision-free twin per program (materials share top→bottom NR's)
    twin_of: dict[str, str] = {}
    for name in plan.scenarios:
        twin_of.setdefault(programs[name], name)
    if plan.vary_model and len(plan.free_seeds) != len(plan.seeds):
        raise ValueError("with vary_model, every seed (robot) needs its collision-free seed")
    free_specs = [
        plan.free_spec(twin_of[p], i) for p in sorted(twin_of) for i in range(len(plan.free_seeds))
    ]
    # collision runs: one job per distinct simulation (cardboard = top→bottom NR)
    specs = {
        (name, s): plan.collision_spec(name, i)
        for name in plan.scenarios
        for i, s in enumerate(plan.seeds)
    }
    unique: dict[str, RunSpec] = {}
    for spec in specs.values():
        unique.setdefault(spec.key(), spec)
    jobs: list[tuple[Callable[[Any], Any], Any]] = [
        (evaluate_free, (s, plan, cache)) for s in free_specs
    ] + [(evaluate_collision, (spec, plan, cache)) for spec in unique.values()]
    done = fan_out(_call, jobs, workers)
    free = done[: len(free_specs)]
    results = dict(zip(unique, done[len(free_specs) :], strict=True))
    coll = {ns: results[spec.key()] for ns, spec in specs.items()}

    # Baseline thresholds, per program, robot and joint, the smallest with no trip:
    # "free": on the program's collision-free runs only (then the collision runs' stretches
    #   before the contact are a held-out false-alarm check);
    # "all" (headline): on those and on every collision run's stretch before its contact, so
    #   the baselines have zero false alarms on all collision-free data of the benchmark.
    names = list(free[0]["peaks"])
    thresholds: dict[str, dict[str, dict[str, list[float]]]] = {"free": {}, "all": {}}
    free_by: dict[str, list[dict[str, Any]]] = {}
    for r in free:
        free_by.setdefault(robot_program(RunSpec(**r["spec"])), []).append(r)
    for prog, f_runs in free_by.items():
        c_runs = [r for r in results.values() if robot_program(RunSpec(**r["spec"])) == prog]
        thresholds["free"][prog] = {
            nm: metrics.zero_fa_threshold(np.asarray(r["peaks"][nm]) for r in f_runs).tolist()
            for nm in names
        }
        thresholds["all"][prog] = {
            nm: metrics.zero_fa_threshold(
                [np.asarray(r["peaks"][nm]) for r in f_runs]
                + [r["baselines"][nm]["pre_peak"] for r in c_runs]
            ).tolist()
            for nm in names
        }
    for run in results.values():
        prog = robot_program(RunSpec(**run["spec"]))
        for nm in names:
            label = "momentum" if nm == _momentum_name(plan.k_o) else nm
            free_thr = np.asarray(thresholds["free"][prog][nm])
            for variant, thr in (
                (label, np.asarray(thresholds["all"][prog][nm])),
                (f"{label}:free-tuned", free_thr),
                (f"{label}:free+margin", (1.0 + FREE_MARGIN) * free_thr),
            ):
                run["methods"][variant] = score_baseline(run, nm, thr, plan)
            if nm == _momentum_name(plan.k_o):
                run["methods"][nm] = run["methods"]["momentum"]

    # closed-loop re-runs: the stop requested at each headline method's trip
    if plan.closed_loop:
        wanted = sorted(
            {
                (key, run["methods"][m]["trip_sample"])
                for key, run in results.items()
                for m in METHODS
                if run["methods"][m]["trip_sample"] is not None
            }
        )
        cl_jobs = [(closed_loop_job, (unique[key], k, plan, cache)) for key, k in wanted]
        reruns = dict(zip(wanted, fan_out(_call, cl_jobs, workers), strict=True))
        for key, run in results.items():
            for m in METHODS:
                k = run["methods"][m]["trip_sample"]
                if k is not None:
                    run["methods"][m]["closed_loop"] = reruns[(key, k)]
    for run in results.values():
        for k in ("baselines", "t_seg", "force_seg"):
            run.pop(k, None)

    report = aggregate(plan, free, coll, thresholds, programs, twin_of)
    report["meta"]["wall_s"] = round(time.perf_counter() - t_start, 1)
    report["meta"]["job_cpu_s"] = round(
        sum(r["wall_s"] for r in free) + sum(r.get("wall_s", 0.0) for r in results.values()), 1
    )
    return report


def _call(fn: Callable[[Any], Any], arg: Any) -> Any:
    return fn(arg)


def aggregate(
    plan: Plan,
    free: list[dict[str, Any]],
    coll: dict[tuple[str, int], dict[str, Any]],
    thresholds: dict[str, dict[str, dict[str, list[float]]]],
    programs: dict[str, str],
    twin_of: dict[str, str],
) -> dict[str, Any]:
    variants = [
        *METHODS,
        "constant:free-tuned",
        "momentum:free-tuned",
        "constant:free+margin",
        "momentum:free+margin",
        *(_momentum_name(k) for k in plan.k_o_sweep),
    ]
    free_seconds = sum(r["seconds"] for r in free)
    fa: dict[str, dict[str, Any]] = {}
    for m in variants:
        # the baselines are tuned on these runs: zero there by construction
        free_fa = sum(r[m]["false_alarms"] for r in free) if m in ("basic", "adaptive") else 0
        pre = [
            (name, seed, r["methods"][m]["false_alarm_t"])
            for (name, seed), r in coll.items()
            if "methods" in r and m in r["methods"] and r["methods"][m]["false_alarm_t"] is not None
        ]
        fa[m] = {
            "collision_free_runs": free_fa,
            "collision_free_seconds": round(free_seconds, 1),
            "collision_runs_before_contact": len(pre),
            "examples": pre[:5],
        }
    for mode in ("basic", "adaptive"):
        fa[mode]["fa_times"] = [r[mode]["fa_times"] for r in free if r[mode]["fa_times"]]

    scen: dict[str, Any] = {}
    for name in plan.scenarios:
        runs = [coll[(name, s)] for s in plan.seeds]
        row: dict[str, Any] = {
            "table": "1-2" if name in plan.table1 else "3-4",
            "program": programs[name],
            "twin": twin_of[programs[name]],
            "first_contact_t": [r.get("first_contact_t") for r in runs],
            "methods": {},
        }
        for m in variants:
            ms = [r["methods"][m] for r in runs if "methods" in r]
            dts = [x["detection_time_s"] for x in ms]
            axes = np.array([x["axes"] for x in ms], dtype=int)
            entry: dict[str, Any] = {
                "detection_ms": metrics.summary(dts, 1000.0),
                "axes_100ms": axes.sum(axis=0).tolist() if len(axes) else [],
                "false_alarm_before_contact": sum(x["false_alarm_t"] is not None for x in ms),
            }
            cl = [x["closed_loop"] for x in ms if "closed_loop" in x]
            if cl:
                entry["force_at_stop_N"] = metrics.summary(
                    [c["force_at_stop_N"] for c in cl], digits=0
                )
                entry["peak_force_N"] = metrics.summary([c["peak_force_N"] for c in cl], digits=0)
                entry["closed_loop_dt_mismatch"] = sum(
                    c["detection_time_s"] is None
                    or abs(c["detection_time_s"] - x["detection_time_s"]) > 1e-9
                    for c, x in zip(cl, [x for x in ms if "closed_loop" in x], strict=True)
                )
                entry["closed_loop_pre_stop_max_diff_a"] = max(c["pre_stop_max_diff_a"] for c in cl)
            row["methods"][m] = entry
        b = [r["methods"]["basic"]["detection_time_s"] for r in runs if "methods" in r]
        a = [r["methods"]["adaptive"]["detection_time_s"] for r in runs if "methods" in r]
        red = [metrics.reduction_pct(x, y) for x, y in zip(b, a, strict=True)]
        row["reduction_pct"] = metrics.summary(red)
        mb, ma = row["methods"]["basic"]["detection_ms"], row["methods"]["adaptive"]["detection_ms"]
        row["reduction_of_medians_pct"] = (
            None
            if mb["median"] is None or ma["median"] is None
            else round(metrics.reduction_pct(mb["median"], ma["median"]) or 0.0, 1)
        )
        scen[name] = row

    overall: dict[str, Any] = {}
    for m in variants:
        dts = [
            coll[(name, s)]["methods"][m]["detection_time_s"]
            for name in plan.scenarios
            for s in plan.seeds
            if "methods" in coll[(name, s)]
        ]
        overall[m] = {
            "detection_ms": metrics.summary(dts, 1000.0),
            "false_alarms_collision_free": fa[m]["collision_free_runs"],
            "false_alarms_before_contact": fa[m]["collision_runs_before_contact"],
        }
    runs_out = [
        {"scenario": name, "seed": seed, **{k: v for k, v in r.items() if k != "spec"}}
        for (name, seed), r in sorted(coll.items())
    ]
    return {
        "meta": _meta(plan),
        "thresholds_a": thresholds,
        "false_alarms": fa,
        "overall": overall,
        "scenarios": scen,
        "free_runs": [
            {
                "scenario": r["spec"]["scenario"],
                "seed": r["spec"]["seed"],
                "basic": r["basic"],
                "adaptive": r["adaptive"],
                "idm_check_a": r["idm_check_a"],
            }
            for r in free
        ],
        "runs": runs_out,
        "paper": PAPER,
    }


def _meta(plan: Plan) -> dict[str, Any]:
    p = asdict(plan)
    p["params"] = plan.params.as_dict()
    p["robots"] = [plan.robot(i) for i in range(len(plan.seeds))]
    return {
        "date_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine(),
        "commit": git_commit(),
        "sim_digest": _sim_digest(),
        "plan": p,
        "units": "detection times in ms; thresholds in A (the observer's r as r/(gear·K_I))",
        "momentum_headline": _momentum_name(plan.k_o),
    }


# -- text tables ----------------------------------------------------------------------------------


def _fmt(s: dict[str, Any], unit: str = "") -> str:
    if s["median"] is None:
        return f"miss {s['missed']}/{s['n']}"
    spread = f" [{s['min']}–{s['max']}]" if s["n"] > 1 else ""
    miss = f" ({s['missed']} miss)" if s["missed"] else ""
    return f"{s['median']}{unit}{spread}{miss}"


def _axes(counts: list[int], n: int) -> str:
    """One character per axis: • all seeds, count if some, _ none (Table 2 style)."""
    return " ".join("•" if c == n else ("_" if c == 0 else str(c)) for c in counts)


def _paper_axes(bits: str) -> str:
    """The paper's axes ("010000") in ``_axes``'s characters."""
    return " ".join("•" if c == "1" else "_" for c in bits)


def render(report: dict[str, Any]) -> str:
    meta = report["meta"]
    plan = meta["plan"]
    n = len(plan["seeds"])
    lines = [
        f"bench.detection  {meta['date_utc']}  {meta['machine']}  arm {plan.get('arm', 'ns12')}, "
        f"rate {plan['rate_hz']:g} Hz, "
        f"seeds {plan['seeds']}, free seeds {plan['free_seeds']}, controller-model seeds "
        f"{plan['robots']}  wall {meta.get('wall_s')} s",
        "",
        "Table 1 analogue: detection time (stop − first contact), ms, median [min–max]",
        f"  {'scenario':28s} {'basic':>22s} {'adaptive':>22s} {'reduction %':>18s}   paper b/a/red",
    ]
    scen = report["scenarios"]
    table12 = {name: row for name, row in scen.items() if row["table"] == "1-2"}
    for name, row in table12.items():
        b, a = row["methods"]["basic"]["detection_ms"], row["methods"]["adaptive"]["detection_ms"]
        p = PAPER["table1"].get(name)
        ptxt = f"{1000 * p[1]:.0f}/{1000 * p[0]:.0f}/{p[2]}" if p else ""
        lines.append(
            f"  {name:28s} {_fmt(b):>22s} {_fmt(a):>22s} {_fmt(row['reduction_pct']):>18s}   {ptxt}"
        )
    lines += [
        "",
        f"Table 2 analogue: axes 1–6 tripping within {plan['axes_window_s'] * 1000:.0f} ms "
        f"(open loop; • = all {n} seeds, digit = that many, _ = none)",
    ]
    for mode in ("basic", "adaptive", "constant", "momentum"):
        for name, row in table12.items():
            paper = PAPER["table2"].get(name)
            ptxt = ""
            if paper and mode in ("basic", "adaptive"):
                ptxt = "paper " + _paper_axes(paper[0 if mode == "basic" else 1])
            lines.append(
                f"  {mode:9s} {name:28s} {_axes(row['methods'][mode]['axes_100ms'], n)}   {ptxt}"
            )
    lines += ["", "Tables 3–4 analogue (materials, top→bottom NR): detection ms, axes in 100 ms"]
    for name, row in {k: r for k, r in scen.items() if r["table"] == "3-4"}.items():
        pa = PAPER["table3"].get(name)
        pax = PAPER["table4"].get(name, "")
        for mode in ("basic", "adaptive"):
            m = row["methods"][mode]
            ptxt = (
                f"paper {1000 * pa:.0f} ms, " + _paper_axes(pax)
                if pa and mode == "adaptive"
                else ""
            )
            lines.append(
                f"  {mode:9s} {name:28s} {_fmt(m['detection_ms']):>22s}  "
                f"{_axes(m['axes_100ms'], n)}   {ptxt}"
            )
    lines += [
        "",
        "All methods, every collision scenario: detection ms median [min–max], "
        "force at the stop / peak force (N, median), false alarms",
    ]
    hdr = f"  {'scenario':28s}" + "".join(f"{m:>27s}" for m in METHODS)
    lines.append(hdr)
    for name, row in scen.items():
        cells = []
        for m in METHODS:
            e = row["methods"][m]
            f = e.get("force_at_stop_N", {}).get("median")
            pk = e.get("peak_force_N", {}).get("median")
            force = f" {f:.0f}/{pk:.0f}N" if f is not None and pk is not None else ""
            cells.append(f"{_fmt(e['detection_ms'])}{force}")
        lines.append(f"  {name:28s}" + "".join(f"{c:>27s}" for c in cells))
    lines.append("  " + "-" * 26)
    for m, o in report["overall"].items():
        s = o["detection_ms"]
        lines.append(
            f"  {m:16s} detected {s['detected']}/{s['n']}, median {s['median']} ms "
            f"[{s['min']}–{s['max']}]; false alarms: collision-free "
            f"{o['false_alarms_collision_free']} (in "
            f"{report['false_alarms'][m]['collision_free_seconds']:.0f} s), "
            f"before contact {o['false_alarms_before_contact']}"
        )
    lines.append(
        "  (constant, momentum: thresholds tuned on the collision-free runs and the "
        "collision runs before contact, so 0 by construction; ':free-tuned': on the "
        "collision-free runs only, 'before contact' held out; ':free+margin': those "
        f"+{100 * FREE_MARGIN:.0f} %)"
    )
    checks = [
        (name, m, e.get("closed_loop_dt_mismatch", 0), e.get("closed_loop_pre_stop_max_diff_a"))
        for name, row in scen.items()
        for m, e in row["methods"].items()
        if m in METHODS
    ]
    bad = [c for c in checks if c[2] or (c[3] is not None and c[3] > 0)]
    lines.append(
        "  closed-loop re-runs: "
        + (
            "detection time and pre-stop samples identical to the open-loop run"
            if not bad
            else f"MISMATCH {bad}"
        )
    )
    idm = max(r["idm_check_a"] for r in report["runs"] + report["free_runs"])
    lines.append(f"  observer's rebuilt controller model vs recorded I_DM: max |Δ| {idm:.2e} A")
    return "\n".join(lines)


# -- plots ----------------------------------------------------------------------------------------


_METHOD_COLORS = {
    "constant": "#7f7f7f",
    "momentum": "#9467bd",
    "basic": "#ff7f0e",
    "adaptive": "#1f77b4",
}


def _arrays(res: BatchResult, lo: int = 0, hi: int | None = None) -> dict[str, Any]:
    """The arrays ``vcs_edge.plot.figure`` reads, for samples lo..hi of a batch run."""
    names = ("t", "residue", "s_coll", "s_ident", "motion", "sensitivity", "collision")
    return {name: getattr(res, name)[lo:hi] for name in names}


def make_plots(report: dict[str, Any], plan: Plan, img_dir: Path, cache: bool) -> list[Path]:
    """The Fig. 11, 14 and 15 analogues and the detection-time bar chart (PNG, ``bench-*``)."""
    from vcs_edge.plot import figure

    img_dir.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    seed, free_seed = plan.seeds[0], plan.free_seeds[0]

    # Fig. 11: a whole collision-free run, init → learning (3 cycles) → set → adapting
    name11 = "paper-left-right-eos" if "paper-left-right-eos" in plan.scenarios else plan.table1[0]
    data = simulate(plan.free_spec(name11, 0), cache)
    res = run_detector(data, plan.params, adaptive=True)
    hi = int(np.searchsorted(data.t, 15.0))
    fig = figure(
        {"kind": "collision-free run, adaptive mode", "robot": f"{plan.arm} (simulated)"},
        _arrays(res, 0, hi),
        joints=[1, 2, 3],
        title=f"Fig. 11 analogue: {name11} without the box, seed {free_seed}",
    )
    out.append(_save(fig, named(img_dir / "bench-fig11-learning.png", plan.arm)))

    # Fig. 14: joint 2 through the adaptation phase up to the collision and its trip
    name14 = "paper-top-bottom-eos" if "paper-top-bottom-eos" in plan.scenarios else plan.table1[0]
    data = simulate(plan.collision_spec(name14, 0), cache)
    res = run_detector(data, plan.params, adaptive=True)
    k0 = data.first_contact_sample or 0
    trips = np.flatnonzero(res.collision[k0:].any(axis=1))
    meta: dict[str, Any] = {"kind": "collision, adaptive mode", "robot": f"{plan.arm} (simulated)"}
    if len(trips):
        k = k0 + int(trips[0])
        meta.update(t=float(data.t[k]), joints=[j + 1 for j in np.flatnonzero(res.collision[k])])
    lo = int(np.searchsorted(data.t, 8.0))
    hi = int(np.searchsorted(data.t, (data.first_contact_t or 10.0) + 0.3))
    fig = figure(
        meta,
        _arrays(res, lo, hi),
        joints=[2],
        marks={"first contact": float(data.first_contact_t or math.nan)},
        title=f"Fig. 14 analogue: {name14}, seed {seed}, joint 2",
    )
    out.append(_save(fig, named(img_dir / "bench-fig14-adaptation.png", plan.arm)))

    out.append(_plot_materials(report, plan, img_dir, cache))
    out.append(_plot_bars(report, plan, img_dir))
    return out


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    return path


def _plot_materials(report: dict[str, Any], plan: Plan, img_dir: Path, cache: bool) -> Path:
    """Fig. 15: the measured current during the contact with each material (joints 2, 3, 5,
    the axes of the vertical move), time from the first contact, adaptive detection marked."""
    seed = plan.seeds[0]
    joints = (2, 3, 5)
    fig = new_figure((11.0, 3.6))
    axes = fig.subplots(1, len(joints), sharex=True)
    colors = {"cardboard": "#8c564b", "polystyrene": "#17becf", "foam": "#bcbd22"}
    for name in plan.materials:
        mat = name.rsplit("-", 1)[-1]
        data = simulate(plan.collision_spec(name, 0), cache)
        t_fc = data.first_contact_t or 0.0
        k0 = data.first_contact_sample or 0
        lo = max(0, k0 - round(0.05 * plan.rate_hz))
        hi = min(len(data.t), k0 + round(0.15 * plan.rate_hz))
        rel = 1000.0 * (data.t[lo:hi] - t_fc)
        run = next(r for r in report["runs"] if r["scenario"] == name and r["seed"] == seed)
        det = run["methods"]["adaptive"]["detection_time_s"]
        for ax, j in zip(axes, joints, strict=True):
            ax.plot(rel, data.measured[lo:hi, j - 1], color=colors.get(mat), lw=0.9, label=mat)
            ax.plot(rel, data.feedforward[lo:hi, j - 1], color=colors.get(mat), lw=0.6, ls=":")
            if det is not None:
                ax.axvline(1000.0 * det, color=colors.get(mat), lw=1.0, ls="--")
    for ax, j in zip(axes, joints, strict=True):
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_title(f"joint {j}", fontsize=9)
        ax.set_xlabel("ms after first contact")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.tick_params(labelsize=8)
    axes[0].set_ylabel("motor current I [A]  (dotted: I_DM)")
    axes[0].legend(fontsize=8, title="dashed: adaptive stop", title_fontsize=7)
    fig.suptitle(
        f"Fig. 15 analogue: current during the contact, top→bottom NR, seed {seed}", fontsize=10
    )
    return _save(fig, named(img_dir / "bench-fig15-materials.png", plan.arm))


def _plot_bars(report: dict[str, Any], plan: Plan, img_dir: Path) -> Path:
    """Detection time per method and scenario: median bars, min–max whiskers, misses noted."""
    scen = report["scenarios"]
    names = list(scen)
    fig = new_figure((max(7.0, 1.5 * len(names) + 2.0), 4.2))
    ax = fig.add_subplot()
    width = 0.8 / len(METHODS)
    for i, m in enumerate(METHODS):
        xs, med, lo, hi = [], [], [], []
        for x, name in enumerate(names):
            s = scen[name]["methods"][m]["detection_ms"]
            pos = x - 0.4 + width * (i + 0.5)
            if s["median"] is None:
                ax.text(pos, 1.0, "miss", rotation=90, ha="center", va="bottom", fontsize=7)
                continue
            xs.append(pos)
            med.append(s["median"])
            lo.append(s["median"] - s["min"])
            hi.append(s["max"] - s["median"])
            if s["missed"]:
                ax.text(
                    pos,
                    s["max"] + 2,
                    f"{s['missed']} miss",
                    rotation=90,
                    ha="center",
                    va="bottom",
                    fontsize=7,
                )
        label = f"momentum (K_O = {plan.k_o:.0f}/s)" if m == "momentum" else m
        ax.bar(xs, med, width, yerr=[lo, hi], capsize=2, color=_METHOD_COLORS[m], label=label)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels([n.replace("paper-", "") for n in names], fontsize=8, rotation=15)
    ax.set_ylabel("detection time = stop − first contact [ms]")
    ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    ax.legend(fontsize=8)
    n = len(plan.seeds)
    ax.set_title(
        f"Detection time at zero false alarms, {plan.rate_hz:g} Hz, median and min–max "
        f"of {n} seed{'s' if n > 1 else ''}",
        fontsize=10,
    )
    return _save(fig, named(img_dir / "bench-detection-times.png", plan.arm))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="CI smoke: 250 Hz, 1 seed, 3 scenarios")
    ap.add_argument(
        "--robot",
        default="ns12",
        help="simulated arm: ns12 (default), puma560 or cobot6 (the real-calibrated cobot); "
        "another arm's report and figures carry its name",
    )
    ap.add_argument("--seeds", type=int, default=None, help="number of collision seeds")
    ap.add_argument("--rate", type=float, default=None, help="sample rate, Hz")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--json",
        type=Path,
        default=None,
        help="report path (full run: bench/results/detection.json; --quick: a temporary directory)",
    )
    ap.add_argument(
        "--img-dir",
        type=Path,
        default=None,
        help="PNG directory (full run: docs/img; --quick: a temporary directory)",
    )
    ap.add_argument("--no-cache", action="store_true")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument(
        "--fixed-model",
        action="store_true",
        help="one robot (the default model error) for every seed: seeds vary the noise only",
    )
    args = ap.parse_args(argv)

    plan = QUICK if args.quick else Plan()
    if args.seeds is not None:
        plan = replace(
            plan,
            seeds=tuple(range(args.seeds)),
            free_seeds=tuple(100 + s for s in range(args.seeds)),
        )
    if args.rate is not None:
        plan = replace(plan, rate_hz=args.rate)
    if args.robot != "ns12":
        from vcs_edge.sim.arms import arm_spec

        plan = replace(plan, arm=arm_spec(args.robot).name)
    if args.fixed_model:
        plan = replace(plan, vary_model=False)
    out_dir = Path(tempfile.mkdtemp(prefix="vcs-detection-")) if args.quick else None
    results = named(RESULTS, plan.arm)
    json_path = args.json or (out_dir / results.name if out_dir else results)
    img_dir = args.img_dir or (out_dir if out_dir else IMG_DIR)
    cache = not args.no_cache

    report = evaluate(plan, workers=args.workers, cache=cache)
    if not args.no_plots:
        t0 = time.perf_counter()
        report["meta"]["images"] = [p.name for p in make_plots(report, plan, img_dir, cache)]
        report["meta"]["plot_s"] = round(time.perf_counter() - t0, 1)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(report, indent=1, default=_json_default) + "\n")
    print(render(report))
    print(f"\nreport: {json_path}" + ("" if args.no_plots else f"\nimages: {img_dir}"))
    return 0


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON serialisable: {type(x)}")


if __name__ == "__main__":
    sys.exit(main())
