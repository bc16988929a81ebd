"""Detector cost per sample and replay throughput (docs/detector.md, "Speed").

    python -m bench.detector_step [--quick] [--json]

Measured side by side in one run, as medians of repeated passes:

* ``step``: µs per ``Detector.step_values`` call at 6 and 12 joints (1 kHz synthetic signal);
* ``floor``: µs per sample of the cheapest possible monitor on the same data, a constant per-joint
  threshold on |I − I_DM| in plain Python — the ratio step/floor tells what the paper's blocks
  cost over the bare minimum, whatever the machine's speed today;
* ``replay``: the whole ``vcs-edge replay`` path on a 1 kHz × 6-joint CSV (parse + detect), as a
  multiple of real time.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from vcs_edge.detector import Detector
from vcs_edge.synthetic import make_run

Rows = list[tuple[float, list[float], list[float]]]


def step_rows(n_joints: int, duration_s: float) -> Rows:
    """(t, I, I_DM) of the synthetic 1 kHz run, as plain floats."""
    run = make_run(rate_hz=1000.0, duration_s=duration_s, n_joints=n_joints, seed=3)
    return list(zip(run.t.tolist(), run.measured.tolist(), run.feedforward.tolist(), strict=True))


def time_step(rows: Rows, n_joints: int) -> float:
    """µs per ``Detector.step_values`` over ``rows``."""
    det = Detector(n_joints)
    step = det.step_values
    t0 = time.perf_counter()
    for t, i, m in rows:
        step(t, i, m)
    return (time.perf_counter() - t0) / len(rows) * 1e6


def time_floor(rows: Rows, n_joints: int) -> float:
    """µs per sample of the cheapest monitor on the same floats (a constant threshold on
    |I − I_DM|)."""
    thr = [1.0] * n_joints
    t0 = time.perf_counter()
    hits = 0
    for _t, i, m in rows:
        hits += any(abs(a - b) > c for a, b, c in zip(i, m, thr, strict=True))
    return (time.perf_counter() - t0) / len(rows) * 1e6


def write_csv(path: Path, duration_s: float) -> int:
    """The tabular replay contract (t, i_k, idm_k, cycle_start) of a 1 kHz × 6-joint synthetic
    run; returns its samples."""
    run = make_run(rate_hz=1000.0, duration_s=duration_s, n_joints=6, seed=4)
    with path.open("w") as f:
        f.write("t," + ",".join(f"i_{k}" for k in range(1, 7)) + ","
                + ",".join(f"idm_{k}" for k in range(1, 7)) + ",cycle_start\n")
        for t, i, m, c in zip(run.t, run.measured, run.feedforward, run.cycle_start, strict=True):
            f.write(f"{t:.6f}," + ",".join(f"{v:.4f}" for v in i) + ","
                    + ",".join(f"{v:.4f}" for v in m) + f",{int(c)}\n")
    return len(run.t)


def quiet_cli(args: list[str]) -> Callable[[], None]:
    """``vcs-edge ARGS`` in process, stdout discarded (what a user runs, minus the start-up)."""
    from vcs_edge.cli import main

    def run() -> None:
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
            code = main(args)
        if code != 0:
            raise RuntimeError(f"vcs-edge {' '.join(args)} exited {code}")

    return run


def _replay_speed(duration_s: float, repeats: int) -> float:
    with tempfile.TemporaryDirectory(prefix="detector_step_") as tmp:
        path = Path(tmp) / "run.csv"
        write_csv(path, duration_s)
        replay = quiet_cli(["replay", str(path), "--json"])
        speeds = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            replay()
            speeds.append(duration_s / (time.perf_counter() - t0))
    return statistics.median(speeds)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="detector step cost and replay throughput")
    ap.add_argument("--quick", action="store_true", help="short signals, few repeats (< 20 s)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    duration = 4.0 if args.quick else 20.0
    repeats = 3 if args.quick else 7
    report: dict[str, object] = {"python": sys.version.split()[0]}
    over_floor: dict[int, float] = {}
    for nj in (6, 12):
        rows = step_rows(nj, duration)
        steps = [time_step(rows, nj) for _ in range(repeats)]
        floors = [time_floor(rows, nj) for _ in range(repeats)]
        step, floor = statistics.median(steps), statistics.median(floors)
        report[f"step_us_{nj}j"] = round(step, 2)
        report[f"floor_us_{nj}j"] = round(floor, 2)
        over_floor[nj] = step / floor
        report[f"step_over_floor_{nj}j"] = round(step / floor, 1)
        report[f"realtime_x_1khz_{nj}j"] = round(1000.0 / step, 1)
    report["replay_csv_x_realtime_1khz_6j"] = round(_replay_speed(duration, repeats), 1)
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key:32s} {value}")
        from bench.compute import REFERENCE_BASELINE, TARGETS

        for nj in (6, 12):  # issue 14's targets, at the speed of the day that set them
            key = f"detector_step_{nj}j_us"
            limit = TARGETS[key][1]
            at_ref = over_floor[nj] * REFERENCE_BASELINE[key]
            print(f"target ≤ {limit:g} µs per {nj}-joint step: {at_ref:.1f} µs at the reference "
                  f"speed: {'met' if at_ref <= limit else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
