"""Parameter sets of the simulator: frozen dataclasses in physical units (s, Hz, A, N, m, rad).

Every figure that shapes the measured or the feedforward current lives here, with its default;
``docs/simulator.md`` lists them with their meaning. Arm-specific defaults (drives, friction,
payload) come from :mod:`vcs_edge.sim.arms`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from vcs_edge.errors import ConfigError


class StopCategory(Enum):
    """IEC 60204-1 stop categories the simulated cell can execute."""

    CAT0 = 0  # drives off at once, mechanical brakes engage
    CAT1 = 1  # controlled deceleration on the drives, then drives off and brakes


class Profile(Enum):
    """Time law of a move: the path parameter s(t) from 0 to 1."""

    TRAPEZOID = "trapezoid"  # constant-acceleration ramps and a constant-velocity cruise
    QUINTIC = "quintic"  # rest-to-rest fifth-order polynomial, no cruise
    # jerk-limited: sin² acceleration pulses over the first and last SMOOTH_RAMP of the move
    # and a constant-velocity cruise between (acceleration and jerk continuous, jerk bounded)
    SMOOTH = "smooth"


SMOOTH_RAMP = 0.36  # fraction of a SMOOTH move in each of its acceleration and deceleration


class Pacing(Enum):
    """How :meth:`Simulation.step` relates simulated time to the wall clock."""

    FAST = "fast"  # as fast as possible
    REALTIME = "realtime"  # sleep so that simulated time tracks the wall clock


@dataclass(frozen=True)
class DriveParams:
    """One joint's motor and gearbox. Torques on the joint side are gear_ratio·K_I·current."""

    gear_ratio: float  # motor turns per joint turn
    torque_constant: float  # K_I, N·m/A at the motor shaft
    current_limit: float  # A, the drive clamps the commanded current to ±this
    rotor_inertia: float  # kg·m² at the motor shaft (reflected as rotor_inertia·gear_ratio²)

    @property
    def current_to_joint_torque(self) -> float:
        """N·m on the joint per ampere of motor current."""
        return self.gear_ratio * self.torque_constant

    @property
    def reflected_inertia(self) -> float:
        """kg·m² the rotor adds to the joint's diagonal inertia."""
        return self.rotor_inertia * self.gear_ratio**2


@dataclass(frozen=True)
class JointFriction:
    """Friction of one joint, joint side: τ_f = (F_c + F_s·e^{-(v/v_s)²})·sgn(v) + F_v·v.

    ``ripple`` makes the dry part position-dependent, as the meshing of a harmonic drive does:
    it is multiplied by ``1 + ripple·sin(ripple_cycles·q)``, ``ripple_cycles`` periods per joint
    turn (twice the gear ratio for a wave generator's two contact zones), so the ripple's
    frequency rises with speed (≈ 10 Hz at 0.3 rad/s for 200 periods per turn).
    """

    coulomb: float  # N·m
    viscous: float  # N·m·s/rad
    stribeck: float = 0.0  # N·m of breakaway above Coulomb (0 = no Stribeck effect)
    stribeck_velocity: float = 0.02  # rad/s, width of the Stribeck dip
    ripple: float = 0.0  # fraction of the dry friction (0 = none)
    ripple_cycles: float = 0.0  # ripple periods per joint turn

    def scaled(self, factor: float) -> JointFriction:
        return JointFriction(
            self.coulomb * factor,
            self.viscous * factor,
            self.stribeck * factor,
            self.stribeck_velocity,
            self.ripple,
            self.ripple_cycles,
        )


@dataclass(frozen=True)
class ThermalDrift:
    """Warm-up of the gearboxes: friction falls from its cold value with a first-order law.

    At time t the friction coefficients are multiplied by ``1 + change·(1 − e^{−(t+t0)/τ})``, so
    a cold robot (t0 = 0) reaches 63 % of the change after ``time_constant`` seconds. This is the
    paper's "slow variation of the robot behaviour" that the adaptation has to follow.
    """

    enabled: bool = True
    time_constant: float = 1200.0  # s: warm-up over tens of minutes
    coulomb_change: float = -0.15  # fraction, cold → warm
    viscous_change: float = -0.35  # fraction, cold → warm (grease viscosity drops most)
    warm_start: float = 0.0  # s of warm-up already done at t = 0 (0 = cold start)

    def factors(self, t: float) -> tuple[float, float]:
        """(Coulomb, viscous) multipliers at simulated time ``t``."""
        if not self.enabled:
            return 1.0, 1.0
        progress = 1.0 - math.exp(-(t + self.warm_start) / self.time_constant)
        return 1.0 + self.coulomb_change * progress, 1.0 + self.viscous_change * progress


@dataclass(frozen=True)
class CurrentSensing:
    """The current loop and the current sensor of every drive."""

    bandwidth_hz: float = 300.0  # first-order current-loop lag from command to actual current
    noise_std: float = 0.02  # A, Gaussian sensor noise (1 σ)
    quantum: float = 0.001  # A, ADC resolution (0 = no quantisation)


@dataclass(frozen=True)
class Payload:
    """A rigid load on the flange; COM in the flange frame (z along the tool)."""

    mass: float  # kg
    com: tuple[float, float, float] = (0.0, 0.0, 0.1)  # m
    inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)  # kg·m² about the COM (0 = a point)

    def with_mass_error(self, percent: float) -> Payload:
        """The payload as declared with a mass ``percent`` off (inertia scaled alike)."""
        factor = 1.0 + percent / 100.0
        return Payload(
            self.mass * factor,
            self.com,
            tuple(v * factor for v in self.inertia),  # type: ignore[arg-type]
        )


class FrictionModel(Enum):
    """What the controller's model knows of friction."""

    MODELLED = "modelled"  # Coulomb + viscous, cold values off by ModelError.friction_error_pct
    NONE = "none"  # no friction term in the feedforward


@dataclass(frozen=True)
class ModelError:
    """How the controller's dynamic model (which yields I_DM) differs from the true robot."""

    link_mass_pct: float = 4.0  # each link's mass off by a draw in ±this %
    link_inertia_pct: float = 10.0  # each link's inertia off by a draw in ±this %
    payload_error_pct: float = 0.0  # declared payload mass vs the actual one (Remark 1)
    friction: FrictionModel = FrictionModel.MODELLED
    friction_error_pct: float = -20.0  # modelled friction vs the true cold friction
    seed: int = 1  # draws the per-link errors; fixed, so --seed only changes the noise

    @staticmethod
    def perfect() -> ModelError:
        return ModelError(0.0, 0.0, 0.0, FrictionModel.MODELLED, 0.0)


@dataclass(frozen=True)
class FeedbackGains:
    """PID on joint position, designed per joint from its inertia at the home pose.

    ``bandwidth_hz`` is the closed-loop natural frequency of the position loop; it is capped at
    ``rate_hz / 20`` so that the digital loop stays well damped at 100 Hz.
    """

    bandwidth_hz: float = 8.0
    damping_ratio: float = 0.9
    integral_hz: float = 1.0  # integral corner (0 = PD only)


@dataclass(frozen=True)
class StopReaction:
    """What the cell does when a stop is requested."""

    category: StopCategory = StopCategory.CAT0
    ignore: bool = False  # record the stop but keep moving (benchmark: let every axis detect)
    brake_delay: float = 0.015  # s from drives-off to brake engagement (cat 0 and end of cat 1)
    brake_torque_factor: float = 1.0  # brake holding torque, × each joint's peak drive torque
    decel_time: float = 0.25  # s, cat-1 controlled ramp of the reference velocity to zero


@dataclass(frozen=True)
class SimTiming:
    """Control and physics rates. The physics runs an integer number of substeps per cycle."""

    rate_hz: float = 1000.0  # control (and sample) rate
    physics_hz: float = 1000.0  # MuJoCo integration rate; raised to rate_hz if lower

    def substeps(self) -> int:
        if self.rate_hz <= 0 or not math.isfinite(self.rate_hz):
            raise ConfigError(f"control rate must be a positive number of Hz, got {self.rate_hz}")
        ratio = max(self.physics_hz, self.rate_hz) / self.rate_hz
        n = round(ratio)
        if abs(ratio - n) > 1e-9:
            raise ConfigError(
                f"control rate {self.rate_hz:g} Hz must divide the physics rate "
                f"{self.physics_hz:g} Hz (e.g. 1000, 500, 250, 200, 100)"
            )
        return n

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class RobotEffects:
    """True-robot effects the controller's model may not know."""

    thermal: ThermalDrift = field(default_factory=ThermalDrift)
    stribeck: bool = True  # add each joint's Stribeck breakaway to the plant's friction
    friction_scale: float = 1.0  # × the arm's nominal friction (0 = a frictionless plant)
