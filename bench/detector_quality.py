"""Detector quality on the synthetic generator: the figures of docs/detector.md.

    python -m bench.detector_quality [--quick] [--preset NAME] [--set key=value ...]

For each sample rate it builds collision-free runs with drift and runs with one collision in a
steady, moving or reversing phase, then compares, at zero false alarms on the collision-free runs:

* ``constant``: a per-joint constant threshold on |R| (the same filtered residue the detector
  uses), tuned in-sample to the largest collision-free |R| of that joint;
* ``basic``: the detector with Coll_bias0 (no adaptation request);
* ``adaptive``: the detector with an adaptation request at 0.6 s and three learning cycles.

A collision counts as detected if any joint trips within 0.5 s of its onset.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from typing import Any

import numpy as np

from bench.common import event_starts, fan_out, parse_set
from vcs_edge.detector import Detector, DetectorParams, preset
from vcs_edge.synthetic import SyntheticRun, make_run

WINDOW_S = 0.5
WARMUP_S = 0.5
PHASES = ("steady", "moving", "reversing")
REQUEST_T = 0.6


def _run_detector(run: SyntheticRun, params: DetectorParams, adaptive: bool):
    det = Detector(run.measured.shape[1], params)
    req = np.zeros(len(run.t), dtype=bool)
    if adaptive:
        req[int(np.searchsorted(run.t, REQUEST_T))] = True
    return det.run_batch(run.t, run.measured, run.feedforward, req, run.cycle_start)


def _score_times(t: np.ndarray, collisions: Any, trips: np.ndarray,
                 t_from: float) -> dict[str, Any]:
    """False alarms outside collision windows and the detection delay of each collision."""
    valid = t >= t_from
    in_window = np.zeros(len(t), dtype=bool)
    delays: list[float | None] = []
    for c in collisions:
        w = (t >= c.t0) & (t < c.t0 + WINDOW_S)
        in_window |= (t >= c.t0 - 0.05) & (t < c.t0 + c.hold_s + 1.0)
        hit = np.flatnonzero(trips & w)
        delays.append(float(t[hit[0]] - c.t0) if len(hit) else None)
    fa = event_starts(t, trips & valid & ~in_window)
    return {"false_alarms": len(fa), "fa_times": fa[:5], "delays": delays}


def _job(kind: str, rate: float, seed: int, phase: str, peak: float,
         params: DetectorParams) -> dict[str, Any]:
    if kind == "clean":
        run = make_run(rate_hz=rate, seed=seed, duration_s=40.0)
    else:
        main = seed % 3 + (seed // 3) % 3  # vary the main joint over 0..4
        run = make_run(rate_hz=rate, seed=seed, duration_s=24.0,
                       collisions=((phase, main, peak),))
    out: dict[str, Any] = {"kind": kind, "rate": rate, "seed": seed, "phase": phase,
                           "peak": peak}
    runs = {mode: _run_detector(run, params, mode == "adaptive") for mode in ("basic", "adaptive")}
    for mode, res in runs.items():
        out[mode] = _score_times(run.t, run.collisions, res.collision.any(axis=1), WARMUP_S)
        out[mode]["final_bias"] = res.coll_bias[-1].round(3).tolist()
    out["abs_r"] = np.abs(runs["basic"].residue)
    out["t"] = run.t
    out["collisions"] = run.collisions
    return out


def evaluate(params: DetectorParams, rates: tuple[float, ...], seeds: int, peaks: tuple[float, ...],
             workers: int = 2) -> dict[str, Any]:
    jobs: list[tuple[str, float, int, str, float, DetectorParams]] = []
    for rate in rates:
        jobs += [("clean", rate, s, "", 0.0, params) for s in range(seeds)]
        jobs += [("collision", rate, 100 + s, ph, pk, params)
                 for s in range(seeds) for ph in PHASES for pk in peaks]
    results = fan_out(_job, jobs, workers)
    report: dict[str, Any] = {}
    for rate in rates:
        clean = [r for r in results if r["rate"] == rate and r["kind"] == "clean"]
        coll = [r for r in results if r["rate"] == rate and r["kind"] == "collision"]
        # constant baseline, tuned in-sample on the clean runs of this rate
        thr = np.max([np.max(r["abs_r"][int(WARMUP_S * rate):], axis=0)
                      for r in clean], axis=0) * 1.0001
        const_delays: dict[tuple[str, float], list[float | None]] = {}
        for r in coll:
            trips = (r["abs_r"] > thr).any(axis=1)
            const_delays.setdefault((r["phase"], r["peak"]), []).extend(
                _score_times(r["t"], r["collisions"], trips, WARMUP_S)["delays"])
        rate_rep: dict[str, Any] = {}
        for mode in ("basic", "adaptive"):
            rate_rep[f"fa_{mode}_clean"] = sum(r[mode]["false_alarms"] for r in clean)
            rate_rep[f"fa_{mode}_collision_runs"] = sum(r[mode]["false_alarms"] for r in coll)
        table = {}
        for ph in PHASES:
            for pk in peaks:
                row = {}
                for mode in ("basic", "adaptive"):
                    ds = [d for r in coll if r["phase"] == ph and r["peak"] == pk
                          for d in r[mode]["delays"]]
                    row[mode] = _summ(ds)
                row["constant"] = _summ(const_delays[(ph, pk)])
                table[f"{ph}@{pk}A"] = row
        rate_rep["table"] = table
        # Totals over all phases, and paired comparisons on the collisions both methods catch.
        # const_delays is ordered by (phase, peak), coll by job order: align by sorting the same way
        order = sorted(coll, key=lambda r: (PHASES.index(r["phase"]), peaks.index(r["peak"])))
        delays = {m: [d for r in order for d in r[m]["delays"]] for m in ("basic", "adaptive")}
        delays["constant"] = [d for ph in PHASES for pk in peaks for d in const_delays[(ph, pk)]]
        rate_rep["totals"] = {m: _summ(v) for m, v in delays.items()}
        rate_rep["paired_ms"] = {
            f"{a}-{b}": _paired(delays[a], delays[b])
            for a, b in (("adaptive", "constant"), ("basic", "constant"), ("adaptive", "basic"))
        }
        rate_rep["fa_examples"] = [
            (r["seed"], r["adaptive"]["fa_times"], r["basic"]["fa_times"])
            for r in clean + coll
            if r["adaptive"]["false_alarms"] or r["basic"]["false_alarms"]
        ][:6]
        report[f"{int(rate)}Hz"] = rate_rep
    return report


def _paired(a: list[float | None], b: list[float | None]) -> dict[str, Any]:
    """Median of a − b (ms) over the collisions both detect, and how often a is sooner."""
    pairs = [(x, y) for x, y in zip(a, b, strict=True) if x is not None and y is not None]
    if not pairs:
        return {"n": 0}
    diffs = [1000.0 * (x - y) for x, y in pairs]
    return {"n": len(pairs), "median_diff_ms": round(statistics.median(diffs), 1),
            "a_sooner": sum(d < 0 for d in diffs), "equal": sum(d == 0 for d in diffs)}


def _summ(delays: list[float | None]) -> dict[str, Any]:
    hits = [d for d in delays if d is not None]
    return {
        "detected": f"{len(hits)}/{len(delays)}",
        "median_ms": round(1000 * statistics.median(hits), 1) if hits else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--rates", default=None, help="sample rates in Hz, comma separated")
    ap.add_argument("--peaks", default=None, help="collision peaks in A, comma separated")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    params = preset(args.preset).updated(parse_set(args.set))
    seeds = 2 if args.quick else args.seeds
    rates = (1000.0,) if args.quick else (100.0, 1000.0)
    peaks = (1.0,) if args.quick else (0.6, 1.2)
    if args.rates:
        rates = tuple(float(r) for r in args.rates.split(","))
    if args.peaks:
        peaks = tuple(float(r) for r in args.peaks.split(","))
    report = evaluate(params, rates, seeds, peaks)
    if args.json:
        print(json.dumps(report))
    else:
        for rate, rep in report.items():
            print(f"== {rate}: FA basic clean={rep['fa_basic_clean']} "
                  f"coll={rep['fa_basic_collision_runs']}  adaptive "
                  f"clean={rep['fa_adaptive_clean']} coll={rep['fa_adaptive_collision_runs']}")
            for name, row in rep["table"].items():
                print(f"  {name:16s} " + "  ".join(
                    f"{m}: {v['detected']:>5s} {v['median_ms']!s:>6}ms" for m, v in row.items()))
            print("  totals  " + "  ".join(f"{m}: {v['detected']} median {v['median_ms']} ms"
                                            for m, v in rep["totals"].items()))
            print("  paired  " + "  ".join(f"{k}: {v}" for k, v in rep["paired_ms"].items()))
            if rep["fa_examples"]:
                print("  FA examples (seed, adaptive, basic):", rep["fa_examples"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
