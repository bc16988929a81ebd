"""Small builders shared by the simulator tests."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from vcs_edge.sim import Simulation, build_config
from vcs_edge.sim.collision import ForceRamp
from vcs_edge.sim.trajectory import Dwell, Program


def hold(
    q: tuple[float, ...],
    seconds: float,
    *,
    rate_hz: float = 250.0,
    ramp: ForceRamp | None = None,
    arm: str = "ns12",
    **overrides: Any,
) -> Simulation:
    """A simulation that holds the joint pose ``q`` (a one-dwell program)."""
    base = build_config(
        "paper-left-right-nr", rate_hz=rate_hz, collision=False, arm=arm, **overrides
    )
    program = Program("hold", tuple(q), (Dwell(seconds),))
    return Simulation(dataclasses.replace(base, program=program, force_ramp=ramp))


def arrays(samples: list[Any]) -> dict[str, np.ndarray]:
    return {
        "t": np.array([s.t for s in samples]),
        "i": np.array([s.measured for s in samples]),
        "idm": np.array([s.feedforward for s in samples]),
        "q": np.array([s.q for s in samples]),
        "qd": np.array([s.qd for s in samples]),
        "force": np.array([s.contact_force for s in samples]),
        "contact": np.array([s.contact for s in samples]),
        "cycle_start": np.array([s.cycle_start for s in samples]),
    }
