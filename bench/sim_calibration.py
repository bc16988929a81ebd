"""Calibration of the simulator's ``cobot6`` preset against real cobot logs (issue 10, item 3).

    python -m bench.sim_calibration [--quick] [--data DIR] [--figure PNG] [--json]

Per joint, on the real collision-free log ``free7.csv`` (random point-to-point motion, 100 Hz)
and on the simulated ``random-ptp`` program of the ``cobot6`` arm (100 Hz, and 1 kHz unless
``--quick``), all on the detector's residue R = LPF(I) − LPF(I_DM)
(:func:`bench.baselines.constant.filtered_residue`):

* ``std`` and ``p99`` of R (A), and ``std(R)/std(I)``: how much of the current the model misses;
* the share of R's power (mean removed) in the bands 0–1, 1–5 and 5–20 Hz;
* ``jump``: the median residue jump at motion onsets, |median R over 0.1–0.3 s after −
  median R over 0.3–0.05 s before|. An onset is where the controller's model current starts
  to move after ≥ 0.5 s at rest (any joint's I_DM slope leaves its rest band; the logs move all
  joints together). It is detected from I_DM only, on the real log (which has no q) and on the
  simulated one alike; the velocity leaves zero there, so the friction the model misses
  switches on. The naive "sign change of I_DM's slope" counts every wiggle of I_DM inside a
  move (hundreds per log on the wrist) and measures noise, not friction.

The simulated runs also give ``jump_rev``: the median jump at the onsets where the joint's own
measured velocity reverses (its previous move went the other way), for information.

The data have no licence: nothing sample-by-sample is written anywhere, only these per-joint
statistics (the figure, the table). Without the data directory it prints one line and exits 0.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.baselines.constant import filtered_residue
from bench.common import ROOT, pyplot, save_figure

DATA = ROOT.parent / "shared" / "data" / "doosan-dev"
FIGURE = ROOT / "docs" / "img" / "sim-calibration.png"
ARM = "cobot6"
SCENARIO = "random-ptp"
BANDS = ((0.0, 1.0), (1.0, 5.0), (5.0, 20.0))
N_JOINTS = 6

FloatArray = np.ndarray[Any, np.dtype[np.floating[Any]]]


@dataclass(frozen=True)
class Log:
    name: str
    t: FloatArray
    measured: FloatArray  # (N, 6) measured current, A
    feedforward: FloatArray  # (N, 6) feedforward current I_DM, A
    qd: FloatArray | None = None  # (N, 6) joint velocity (simulated runs only)


def load_real(path: Path) -> Log:
    """A real log, parsed by replay's own reader (as ``bench.real`` reads it)."""
    from bench.real import read_arrays

    return Log(f"real {path.name}", *read_arrays(path))


def simulate(rate_hz: float, program_seed: int, seed: int = 0) -> Log:
    from vcs_edge.sim import Simulation
    from vcs_edge.sim.scenarios import default_duration

    sim = Simulation.from_scenario(
        SCENARIO, seed=seed, rate_hz=rate_hz, arm=ARM, program_seed=program_seed
    )
    samples = list(sim.run(default_duration(SCENARIO)))
    t, i, idm, qd = (
        np.array([getattr(s, k) for s in samples], dtype=float)
        for k in ("t", "measured", "feedforward", "qd")
    )
    return Log(f"sim {ARM} {rate_hz:g} Hz program {program_seed}", t, i, idm, qd)


def _low_pass_model(log: Log) -> FloatArray:
    # the detector's filter on I_DM alone: its difference with the residue's filtered I
    zero = np.zeros_like(log.feedforward)
    return -filtered_residue(log.t, zero, log.feedforward)


def motion_onsets(t: FloatArray, idm_filtered: FloatArray, rest_s: float = 0.5) -> list[int]:
    """Samples where I_DM starts to move after ``rest_s`` seconds at rest (any joint)."""
    dt = float(np.median(np.diff(t)))
    slope = np.abs(np.diff(idm_filtered, axis=0)) / dt  # A/s
    live = idm_filtered.std(axis=0) > 0.02  # joints whose model current moves at all
    if not np.any(live):
        return []
    scale = np.percentile(slope[:, live], 95, axis=0)
    moving = np.any(slope[:, live] > 0.03 * scale, axis=1)
    need = round(rest_s / dt)
    onsets, still = [], 0
    for k, m in enumerate(moving):
        if m:
            if still >= need:
                onsets.append(k + 1)
            still = 0
        else:
            still += 1
    return onsets


def _window(x: FloatArray, t: FloatArray, k: int, a: float, b: float) -> float:
    m = (t >= t[k] + a) & (t < t[k] + b)
    return float(np.median(x[m])) if np.any(m) else float("nan")


def _jumps(r: FloatArray, t: FloatArray, onsets: list[int]) -> list[float]:
    out = []
    for k in onsets:
        before = _window(r, t, k, -0.3, -0.05)
        after = _window(r, t, k, 0.1, 0.3)
        if np.isfinite(before) and np.isfinite(after):
            out.append(abs(after - before))
    return out


def _reversals(qd: FloatArray, t: FloatArray, onsets: list[int]) -> list[int]:
    """Onsets after which the joint moves the other way than in its previous move."""
    out, last = [], 0.0
    for k in onsets:
        m = (t >= t[k]) & (t < t[k] + 1.0)
        v = float(np.mean(qd[m]))
        if last != 0.0 and v * last < 0.0:
            out.append(k)
        if v != 0.0:
            last = v
    return out


def statistics(log: Log) -> list[dict[str, float]]:
    r = filtered_residue(log.t, log.measured, log.feedforward)
    onsets = motion_onsets(log.t, _low_pass_model(log))
    dt = float(np.median(np.diff(log.t)))
    freq = np.fft.rfftfreq(len(log.t), dt)
    rows = []
    for j in range(N_JOINTS):
        rj = r[:, j]
        power = np.abs(np.fft.rfft(rj - rj.mean())) ** 2
        total = float(power.sum()) or 1.0
        row = {
            "std": float(rj.std()),
            "p99": float(np.percentile(np.abs(rj), 99)),
            "ratio": float(rj.std() / max(log.measured[:, j].std(), 1e-9)),
        }
        for lo, hi in BANDS:
            row[f"band_{lo:g}_{hi:g}"] = float(power[(freq >= lo) & (freq < hi)].sum() / total)
        jumps = _jumps(rj, log.t, onsets)
        row["jump"] = float(np.median(jumps)) if jumps else float("nan")
        row["onsets"] = float(len(jumps))
        if log.qd is not None:
            rev = _jumps(rj, log.t, _reversals(log.qd[:, j], log.t, onsets))
            row["jump_rev"] = float(np.median(rev)) if rev else float("nan")
        rows.append(row)
    return rows


def pooled(per_run: list[list[dict[str, float]]]) -> list[dict[str, float]]:
    """Median over runs, per joint and statistic."""
    out = []
    for j in range(N_JOINTS):
        keys = per_run[0][j].keys()
        out.append({k: float(np.nanmedian([run[j][k] for run in per_run])) for k in keys})
    return out


COLUMNS = (
    ("std", "R std A", "{:.2f}"),
    ("p99", "p99|R| A", "{:.2f}"),
    ("ratio", "std R/I", "{:.2f}"),
    ("band_0_1", "0-1 Hz", "{:.3f}"),
    ("band_1_5", "1-5 Hz", "{:.3f}"),
    ("band_5_20", "5-20 Hz", "{:.3f}"),
    ("jump", "onset jump A", "{:.2f}"),
)


def table(results: dict[str, list[dict[str, float]]]) -> str:
    """A Markdown table: one row per joint and source."""
    head = ["joint", "source", *[c[1] for c in COLUMNS], "sim/real std"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    real = results.get("real")
    for j in range(N_JOINTS):
        for name, rows in results.items():
            row = rows[j]
            cells = [str(j + 1), name, *[fmt.format(row[key]) for key, _, fmt in COLUMNS]]
            cells.append(f"{row['std'] / real[j]['std']:.2f}" if real and name != "real" else "")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(results: dict[str, list[dict[str, float]]], path: Path, command: str) -> None:
    plt = pyplot()

    panels = (
        ("std", "residue std (A)"),
        ("p99", "p99 of |R| (A)"),
        ("ratio", "std(R) / std(I)"),
        ("band_5_20", "share of R power in 5–20 Hz"),
        ("band_1_5", "share of R power in 1–5 Hz"),
        ("jump", "median R jump at motion onsets (A)"),
    )
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
    joints = np.arange(1, N_JOINTS + 1)
    width = 0.8 / len(results)
    for ax, (key, title) in zip(axes.flat, panels, strict=True):
        for s, (name, rows) in enumerate(results.items()):
            ax.bar(
                joints + (s - (len(results) - 1) / 2) * width,
                [row[key] for row in rows],
                width,
                label=name,
            )
        ax.set_title(title, fontsize=10)
        ax.set_xticks(joints)
        ax.set_xlabel("joint")
        ax.grid(axis="y", alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(f"cobot6 preset vs real cobot log (free7, 100 Hz): {command}", fontsize=10)
    save_figure(fig, path, 90)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.sim_calibration", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="one 100 Hz run, no figure (< 1 min)")
    parser.add_argument("--data", type=Path, default=DATA, help=f"log directory (default {DATA})")
    parser.add_argument("--programs", type=int, default=3, help="random programs (full run)")
    parser.add_argument("--figure", type=Path, default=None, help=f"PNG (full: {FIGURE})")
    parser.add_argument("--json", action="store_true", help="print the statistics as JSON")
    args = parser.parse_args(argv)

    real_path = args.data / "free7.csv"
    if not real_path.is_file():
        print(f"sim_calibration: skipped, no real log at {real_path} (see --data)")
        return 0
    start = time.monotonic()
    results: dict[str, list[dict[str, float]]] = {"real": statistics(load_real(real_path))}
    programs = 1 if args.quick else max(1, args.programs)
    results["sim 100 Hz"] = pooled([statistics(simulate(100.0, p)) for p in range(programs)])
    if not args.quick:
        results["sim 1 kHz"] = statistics(simulate(1000.0, 0))
    command = "python -m bench.sim_calibration" + (" --quick" if args.quick else "")
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        print(f"{command}: real {real_path}, sim {ARM}/{SCENARIO}, programs 0..{programs - 1}")
        print(table(results))
        sims = [r for name, r in results.items() if name != "real"]
        for j in range(N_JOINTS):
            real = results["real"][j]
            worst = max(max(s[j]["std"] / real["std"], real["std"] / s[j]["std"]) for s in sims)
            jr = [s[j].get("jump_rev", float("nan")) for s in sims]
            print(f"joint {j + 1}: worst std factor {worst:.2f}, sim reversal jumps {jr}")
    path = args.figure if args.figure is not None else (None if args.quick else FIGURE)
    if path is not None:
        figure(results, path, command)
        print(f"figure: {path}")
    print(f"wall {time.monotonic() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
