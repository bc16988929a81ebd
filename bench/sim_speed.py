"""Simulator speed: how many times faster than real time the cell steps (medians of repeats).

    python -m bench.sim_speed [--scenario NAME] [--rate HZ] [--duration S] [--repeat N] [--json]

Each repeat builds the scenario once (not timed), then times ``Simulation.step`` over the whole
run, split into the collision-free part and the part after the obstacle comes in, and times a
bare ``mj_step`` of the same plant for reference. The figure of docs/simulator.md is the
median real-time factor of the whole run at 1 kHz for the paper-left-right-eos preset.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

from vcs_edge.sim import Simulation


def _one_run(scenario: str, rate: float, duration: float) -> dict[str, float]:
    sim = Simulation.from_scenario(scenario, rate_hz=rate)
    insert = sim.config.obstacle.insert_time if sim.config.obstacle else duration
    n = round(duration * rate)
    split = min(n, round(insert * rate))
    t0 = time.perf_counter()
    for _ in range(split):
        sim.step()
    t1 = time.perf_counter()
    for _ in range(n - split):
        sim.step()
    t2 = time.perf_counter()
    free = split / rate
    after = (n - split) / rate
    return {
        "realtime_factor": duration / (t2 - t0),
        "free_realtime_factor": free / (t1 - t0) if split else float("nan"),
        "obstacle_realtime_factor": after / (t2 - t1) if n > split else float("nan"),
        "step_us": (t2 - t0) / n * 1e6,
    }


def _mj_step_us(scenario: str, steps: int = 5000) -> float:
    import mujoco

    sim = Simulation.from_scenario(scenario, collision=False)
    model, data = sim._plant.model, sim._plant.data  # the plant, for a bare-step reference
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / steps * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.sim_speed", description=__doc__)
    parser.add_argument("--scenario", default="paper-left-right-eos")
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--duration", type=float, default=15.0, help="robot seconds per repeat")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="one JSON object instead of text")
    args = parser.parse_args(argv)

    runs = [_one_run(args.scenario, args.rate, args.duration) for _ in range(args.repeat)]
    result: dict[str, Any] = {
        "scenario": args.scenario,
        "rate_hz": args.rate,
        "duration_s": args.duration,
        "repeats": args.repeat,
    }
    for key in runs[0]:
        result[key] = round(statistics.median(r[key] for r in runs), 2)
    result["mj_step_us"] = round(_mj_step_us(args.scenario), 2)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{args.scenario} at {args.rate:g} Hz, {args.duration:g} s, median of {args.repeat}:")
        print(f"  whole run            {result['realtime_factor']:6.1f} x real time")
        print(f"  before the obstacle  {result['free_realtime_factor']:6.1f} x real time")
        print(f"  with the obstacle    {result['obstacle_realtime_factor']:6.1f} x real time")
        print(
            f"  per control cycle    {result['step_us']:6.1f} us (bare mj_step "
            f"{result['mj_step_us']:.1f} us)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
