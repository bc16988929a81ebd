"""What one simulation run depends on (:class:`SimConfig`): the program, the arm and every
modelled effect. Its own module so that scenarios build it without importing the simulation
(which builds runs from scenarios)."""

from __future__ import annotations

from dataclasses import dataclass, field

from vcs_edge.sim.collision import ForceRamp, Obstacle
from vcs_edge.sim.params import (
    CurrentSensing,
    FeedbackGains,
    ModelError,
    Payload,
    RobotEffects,
    SimTiming,
    StopReaction,
)
from vcs_edge.sim.trajectory import Program


@dataclass(frozen=True)
class SimConfig:
    """Everything a run depends on. Same config and seed: same samples, bit for bit."""

    program: Program
    arm: str = "ns12"
    timing: SimTiming = field(default_factory=SimTiming)
    sensing: CurrentSensing = field(default_factory=CurrentSensing)
    effects: RobotEffects = field(default_factory=RobotEffects)
    model_error: ModelError = field(default_factory=ModelError)
    gains: FeedbackGains = field(default_factory=FeedbackGains)
    stop: StopReaction = field(default_factory=StopReaction)
    payload: Payload | None = None  # None: the arm's default payload
    obstacle: Obstacle | None = None
    force_ramp: ForceRamp | None = None
    seed: int = 0  # sensor noise
