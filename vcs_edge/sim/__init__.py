"""Robot simulator for hardware-in-the-loop: a MuJoCo 6-axis arm under its own controller.

The measured currents carry the rigid-body dynamics, friction (drifting as the gearboxes warm
up), payload, sensor noise and real contacts with objects in the cell; the feedforward currents
I_DM come from the controller's *imperfect* model of the reference trajectory (eq. 2 of Indri
et al., 2017). See docs/simulator.md.

MuJoCo (the 'sim' extra) is imported only when a :class:`Simulation` is built, and the names
below are loaded on first use, so importing this package costs nothing.

    sim = Simulation.from_scenario("paper-left-right-eos", seed=1, rate_hz=1000)
    for _ in range(15_000):
        sample = sim.step()          # one control cycle -> SimSample
        ...                          # detector; on a collision: sim.request_stop("detector")
    print(sim.result.detection_time)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vcs_edge.sim._deps import SimDependencyError
    from vcs_edge.sim.params import Pacing, StopCategory
    from vcs_edge.sim.run_config import SimConfig
    from vcs_edge.sim.scenarios import SCENARIOS, build_config, list_scenarios
    from vcs_edge.sim.simulation import (
        ArmState,
        SimResult,
        SimSample,
        Simulation,
    )

_EXPORTS = {
    "SimDependencyError": "vcs_edge.sim._deps",
    "Pacing": "vcs_edge.sim.params",
    "StopCategory": "vcs_edge.sim.params",
    "SCENARIOS": "vcs_edge.sim.scenarios",
    "build_config": "vcs_edge.sim.scenarios",
    "list_scenarios": "vcs_edge.sim.scenarios",
    "ArmState": "vcs_edge.sim.simulation",
    "SimConfig": "vcs_edge.sim.run_config",
    "SimResult": "vcs_edge.sim.simulation",
    "SimSample": "vcs_edge.sim.simulation",
    "Simulation": "vcs_edge.sim.simulation",
}

__all__ = [
    "SCENARIOS",
    "ArmState",
    "Pacing",
    "SimConfig",
    "SimDependencyError",
    "SimResult",
    "SimSample",
    "Simulation",
    "StopCategory",
    "build_config",
    "list_scenarios",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'vcs_edge.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
