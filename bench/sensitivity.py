"""Sensitivity: the smallest flange force that trips each joint, basic and adaptive modes.

    python -m bench.sensitivity [--quick] [--seeds N] [--ramp-rate N_PER_S] [--out FILE]

Each case runs the simulator with a force ramp on the TCP (``ForceRamp``: F = rate·(t − t0),
up to a 500 N plateau) starting mid-stroke of cycle ``RAMP_CYCLE``, and streams every sample
into two detectors built from the same parameters (``configs/ns12.yaml`` by default):

* ``basic``: Coll_bias = Coll_bias0 (no request);
* ``adaptive``: a request at the start of cycle ``REQUEST_CYCLE``, three learning cycles
  (eq. 15), so the learned bias is in force when the ramp starts.

The robot ignores the detectors (nothing calls ``request_stop``), so every joint can trip in
turn: the figure per joint is the contact force of the sample at which that joint first trips
(its measured current is the one the detector judged). Trips before the ramp are false
alarms and are counted apart. The cases push along different directions and poses so that
different axes carry the load: +y opposing the left→right stroke (axis 1, at NR and EOS), up
against the top→bottom stroke (axes 2, 3, 5, at NR and EOS), and −x toward the base during the
left→right stroke (axes 2, 3). Each figure is the median over noise and controller-model seeds.

The full run writes ``bench/results/sensitivity.json`` and ``docs/img/sensitivity-force.png``;
``--quick`` (< 20 s) writes nothing unless ``--out`` is given.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench import common
from vcs_edge.detector import Detector, DetectorParams

MODES = ("basic", "adaptive")
REQUEST_CYCLE = 1
"""As in bench.soak: cycle 0 holds the detector's warm-up, so the request comes one cycle later."""
RAMP_CYCLE = 4
"""The ramp starts in this 0-based cycle: after the request cycle and three learning cycles."""
TAIL_S = 0.5
"""Simulated seconds after the ramp reaches its plateau."""
OUT = Path("bench/results/sensitivity.json")
IMG = Path("docs/img/sensitivity-force.png")


@dataclass(frozen=True, slots=True)
class Case:
    """A pose and a push direction: a scenario with a force ramp."""

    name: str
    scenario: str
    position: str
    direction: tuple[float, float, float] | None = None
    """Unit vector in the base frame; None = the preset's (opposing the motion)."""
    note: str = ""


CASES: tuple[Case, ...] = (
    Case("left-right-nr+y", "force-ramp", "NR", None, "+y against the stroke, near the base"),
    Case("left-right-eos+y", "force-ramp", "EOS", None, "+y against the stroke, far out"),
    Case("top-bottom-nr+z", "paper-top-bottom-nr", "NR", None, "up against the descent"),
    Case("top-bottom-eos+z", "paper-top-bottom-eos", "EOS", None, "up, far out"),
    Case("left-right-nr-x", "force-ramp", "NR", (-1.0, 0.0, 0.0), "toward the base, mid-stroke"),
)


# -- the metric (pure, tested on synthetic input) ---------------------------------------------


class FirstTrips:
    """Per joint: the time, contact force and motion state of its first trip at or after
    ``t_from`` (the ramp start); trips before it are false alarms, counted per joint."""

    def __init__(self, n_joints: int, t_from: float) -> None:
        self.t_from = t_from
        self.t: list[float | None] = [None] * n_joints
        self.force: list[float | None] = [None] * n_joints
        self.state: list[str | None] = [None] * n_joints
        self.false_trips = [0] * n_joints
        self.first_any: tuple[float, float, list[int]] | None = None

    def update(
        self, t: float, force: float, collision: Sequence[bool], motion: Sequence[Any] = ()
    ) -> None:
        if True not in collision:
            return
        if t < self.t_from:
            for j, c in enumerate(collision):
                if c:
                    self.false_trips[j] += 1
            return
        if self.first_any is None:
            self.first_any = (t, force, [j + 1 for j, c in enumerate(collision) if c])
        for j, c in enumerate(collision):
            if c and self.t[j] is None:
                self.t[j] = t
                self.force[j] = force
                self.state[j] = motion[j].name if motion else None

    def as_dict(self) -> dict[str, Any]:
        stop = self.first_any
        return {
            "t": self.t,
            "force_n": [None if f is None else round(f, 2) for f in self.force],
            "motion": self.state,
            "false_trips_before_ramp": self.false_trips,
            "stop": None
            if stop is None
            else {"t": stop[0], "force_n": round(stop[1], 2), "joints": stop[2]},
        }


def median_or_none(values: Sequence[float | None]) -> float | None:
    """Median of the detected values; None if none was detected."""
    got = [v for v in values if v is not None]
    return round(statistics.median(got), 2) if got else None


def summarise(runs: Sequence[dict[str, Any]], n_joints: int) -> dict[str, Any]:
    """Per case and mode: the median force at first trip per joint over seeds, with counts."""
    out: dict[str, Any] = {}
    for case in dict.fromkeys(r["case"] for r in runs):
        mine = [r for r in runs if r["case"] == case]
        out[case] = {}
        for mode in MODES:
            per_joint = []
            for j in range(n_joints):
                forces = [r["modes"][mode]["force_n"][j] for r in mine]
                got = [f for f in forces if f is not None]
                per_joint.append(
                    {
                        "median_n": median_or_none(forces),
                        "min_n": min(got) if got else None,
                        "max_n": max(got) if got else None,
                        "detected": len(got),
                        "of": len(forces),
                    }
                )
            stops = [r["modes"][mode]["stop"] for r in mine]
            out[case][mode] = {
                "joints": per_joint,
                "stop_median_n": median_or_none([s["force_n"] if s else None for s in stops]),
                "stop_joints": [s["joints"] if s else None for s in stops],
                "false_trips_before_ramp": sum(
                    sum(r["modes"][mode]["false_trips_before_ramp"]) for r in mine
                ),
            }
    return out


# -- one run --------------------------------------------------------------------------------


def run_case(
    case: Case, seed: int, rate_hz: float, ramp_rate: float, params: DetectorParams
) -> dict[str, Any]:
    from vcs_edge.sim import Simulation, build_config

    wall0 = time.perf_counter()
    config = build_config(
        case.scenario,
        seed=seed,
        rate_hz=rate_hz,
        position=case.position,
        force_ramp=True,
        force_ramp_rate=ramp_rate,
        collision_cycle=RAMP_CYCLE,
        model_seed=seed,
    )
    ramp = config.force_ramp
    assert ramp is not None
    if case.direction is not None:
        ramp = dataclasses.replace(ramp, direction=case.direction)
        config = dataclasses.replace(config, force_ramp=ramp)
    sim = Simulation(config)
    n = sim.n_joints
    dets = {m: Detector(n, params) for m in MODES}
    trips = {m: FirstTrips(n, ramp.start_time) for m in MODES}
    duration = ramp.start_time + ramp.max_force / ramp.rate + TAIL_S
    basic_step = dets["basic"].step_values
    adapt_step = dets["adaptive"].step_values
    fb, fa = trips["basic"], trips["adaptive"]
    # the applied Coll_bias (floor and guard included) when the ramp starts
    bias_at_ramp: dict[str, list[float]] = {}
    for s, request in common.samples_with_request(sim, round(duration * rate_hz), REQUEST_CYCLE):
        db = basic_step(s.t, s.measured, s.feedforward, False, s.cycle_start)
        da = adapt_step(s.t, s.measured, s.feedforward, request, s.cycle_start)
        fb.update(s.t, s.contact_force, db.collision, db.motion)
        fa.update(s.t, s.contact_force, da.collision, da.motion)
        if not bias_at_ramp and s.t >= ramp.start_time:
            bias_at_ramp = {
                "basic": [round(v, 4) for v in db.coll_bias],
                "adaptive": [round(v, 4) for v in da.coll_bias],
            }
    return {
        "case": f"{case.name}@{ramp_rate:g}",
        "pose": case.name,
        "seed": seed,
        "ramp": {
            "start_t": ramp.start_time,
            "rate_n_per_s": ramp.rate,
            "max_n": ramp.max_force,
            "direction": list(ramp.direction),
        },
        "modes": {
            m: {**trips[m].as_dict(), "coll_bias_at_ramp": bias_at_ramp.get(m)} for m in MODES
        },
        "wall_s": round(time.perf_counter() - wall0, 2),
    }


# -- output ---------------------------------------------------------------------------------


def plot(result: dict[str, Any], png: Path, ramp_rate: float) -> None:
    plt = common.pyplot()

    summary = result["summary"]
    cases = [c for c in summary if c.endswith(f"@{ramp_rate:g}")]
    n = result["n_joints"]
    fig, axes = plt.subplots(
        1, len(cases), figsize=(3.2 * len(cases), 3.2), sharey=True, squeeze=False
    )
    width = 0.38
    for ax, case in zip(axes[0], cases, strict=True):
        for k, mode in enumerate(MODES):
            vals = [summary[case][mode]["joints"][j]["median_n"] for j in range(n)]
            xs = [j + 1 + (k - 0.5) * width for j in range(n)]
            ax.bar(xs, [v if v is not None else 0.0 for v in vals], width, label=mode)
            for x, v in zip(xs, vals, strict=True):
                if v is None:
                    ax.text(x, 5, "–", ha="center", fontsize=7)
        ax.set_title(case.split("@")[0], fontsize=8)
        ax.set_xticks(range(1, n + 1), [f"J{j}" for j in range(1, n + 1)], fontsize=7)
        ax.grid(axis="y", alpha=0.3)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("force at first trip (N), median", fontsize=8)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(
        f"flange force ramp {ramp_rate:g} N/s: force at each joint's first "
        f"trip ('–': no trip up to {result['ramp_max_n']:g} N)",
        fontsize=9,
    )
    common.save_figure(fig, png, 110)


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.0f}"


def table(result: dict[str, Any]) -> str:
    """The markdown table of the medians (N) per case, mode and joint."""
    n = result["n_joints"]
    head = "| case @ N/s | mode | " + " | ".join(f"J{j + 1}" for j in range(n)) + " | stop |"
    lines = [head, "|" + "---|" * (n + 3)]
    for case, per_mode in result["summary"].items():
        for mode in MODES:
            s = per_mode[mode]
            cells = []
            for j in s["joints"]:
                cell = _fmt(j["median_n"])
                if j["median_n"] is not None and j["detected"] < j["of"]:
                    cell += f" ({j['detected']}/{j['of']})"
                cells.append(cell)
            lines.append(
                f"| {case} | {mode} | " + " | ".join(cells) + f" | {_fmt(s['stop_median_n'])} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = common.simulation_parser("bench.sensitivity", __doc__, OUT)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument(
        "--ramp-rates",
        default="200,1000",
        help="force ramp slopes, N/s, comma-separated (200: the preset's quasi-static push)",
    )
    parser.add_argument(
        "--plot", type=Path, default=None, help=f"figure, one per ramp rate (full: {IMG})"
    )
    args = parser.parse_args(argv)

    from vcs_edge.config import load_config

    params = load_config(args.config).detector
    cases = CASES[:2] if args.quick else CASES
    seeds = [1] if args.quick else list(range(1, args.seeds + 1))
    out = args.out if args.out is not None or args.quick else OUT
    png = args.plot if args.plot is not None or args.quick else IMG
    rates = [float(v) for v in args.ramp_rates.split(",")]
    if args.quick:
        rates = rates[:1]
    jobs = [(c, s, args.rate, r, params) for r in rates for c in cases for s in seeds]
    started, wall0 = common.utc_now(), time.perf_counter()
    runs = common.fan_out(run_case, jobs, args.workers)
    wall = time.perf_counter() - wall0
    n_joints = len(runs[0]["modes"]["basic"]["force_n"])
    result: dict[str, Any] = {
        **common.run_metadata(common.command_line("bench.sensitivity", argv), started, wall),
        "rate_hz": args.rate,
        "ramp_rates_n_per_s": rates,
        "ramp_max_n": runs[0]["ramp"]["max_n"],
        "request_cycle": REQUEST_CYCLE,
        "ramp_cycle": RAMP_CYCLE,
        "seeds": seeds,
        "cases": [dataclasses.asdict(c) for c in cases],
        "detector_config": str(args.config),
        "detector_params": params.as_dict(),
        "n_joints": n_joints,
        "summary": summarise(runs, n_joints),
        "runs": runs,
    }
    print(f"sensitivity: {len(runs)} runs in {wall:.0f} s (median force at first trip, N)")
    print(table(result))
    if out is not None:
        common.write_json(out, result)
        print(f"wrote {out}")
    if png is not None:
        for r in rates:
            name = png.with_name(f"{png.stem}-{r:g}{png.suffix}")
            plot(result, name, r)
            print(f"wrote {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
