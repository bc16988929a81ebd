"""The simulated arms: geometry (:mod:`vcs_edge.sim.dh`), drives, friction, payload, cell layout.

``ns12`` is the default, a 12 kg-class industrial arm like the paper's COMAU NS 12; ``puma560`` is
the lighter variant with fully published dynamics, so that results are not tuned to one arm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from vcs_edge.errors import ConfigError
from vcs_edge.sim.dh import COBOT6, MODELS_DIR, NS12, PUMA560, ArmGeometry
from vcs_edge.sim.params import (
    CurrentSensing,
    DriveParams,
    FrictionModel,
    JointFriction,
    ModelError,
    Payload,
)


@dataclass(frozen=True)
class CellLayout:
    """Where the paper's linear moves run for this arm (TCP coordinates, m, base frame).

    Left→right lines run along y at height ``line_height``, at a distance ``nr_x`` (near the
    robot base) or ``eos_x`` (near the edge of the workspace) in x; top→bottom lines run down
    along z at the same x, from ``vertical_top`` to ``vertical_bottom``.
    """

    line_height: float
    half_stroke: float
    nr_x: float
    eos_x: float
    vertical_top: float
    vertical_bottom: float
    box_size: tuple[float, float, float]  # m, full edge lengths of the obstacle


@dataclass(frozen=True)
class ArmSpec:
    name: str
    geometry: ArmGeometry
    drives: tuple[DriveParams, ...]
    friction: tuple[JointFriction, ...]  # cold values
    payload: Payload  # the default actual payload (tool + part)
    tool_length: float  # m, flange to TCP along the flange z axis
    tool_radius: float  # m, of the cylindrical tool (collision geometry)
    home: tuple[float, ...]  # rad, a tool-down pose used as the IK seed and the gain design pose
    max_joint_decel: tuple[float, ...]  # rad/s², braking capability (cat-1 ramp floor)
    layout: CellLayout
    description: str
    # defaults of the controller's model and of the current sensing for this arm (a scenario
    # override changes them as for any arm)
    model_error: ModelError = field(default_factory=ModelError)
    sensing: CurrentSensing = field(default_factory=CurrentSensing)
    # rad, ± span of the random point-to-point targets around home (program random-ptp)
    ptp_span: tuple[float, ...] = (1.0, 0.4, 0.5, 1.0, 0.8, 1.2)

    @property
    def xml_path(self) -> Path:
        return MODELS_DIR / f"{self.geometry.name}.xml"

    @property
    def n_joints(self) -> int:
        return len(self.drives)


def _ns12() -> ArmSpec:
    # Drive figures: typical of the AC servos and cycloidal/RV reducers of a 12 kg-class arm
    # (K_I 0.8 N·m/A on the main axes, 0.45 on the wrist; ratios 50–153). Estimates, not COMAU's.
    main = 1.6e-4  # kg·m², a ~2.5 kW servo rotor (with brake)
    wrist = 2.5e-5
    drives = (
        DriveParams(147.0, 0.82, 24.0, main),
        DriveParams(153.0, 0.82, 30.0, main),
        DriveParams(141.0, 0.82, 24.0, 1.2e-4),
        DriveParams(80.0, 0.45, 10.0, wrist),
        DriveParams(80.0, 0.45, 10.0, wrist),
        DriveParams(50.0, 0.45, 6.0, 1.5e-5),
    )
    # Joint-side friction, a few % of each axis's rated torque (cold gearbox), Stribeck +30 %.
    friction = (
        JointFriction(25.0, 30.0, 7.5),
        JointFriction(30.0, 35.0, 9.0),
        JointFriction(20.0, 25.0, 6.0),
        JointFriction(4.0, 3.0, 1.2),
        JointFriction(4.0, 3.0, 1.2),
        JointFriction(2.0, 1.5, 0.6),
    )
    return ArmSpec(
        name="ns12",
        geometry=NS12,
        drives=drives,
        friction=friction,
        payload=Payload(8.0, (0.0, 0.0, 0.12), (0.04, 0.04, 0.02)),
        tool_length=0.25,
        tool_radius=0.05,
        home=(0.0, 0.16, 0.14, 0.0, 1.27, 0.0),  # TCP at (1.1, 0, 0.75) m, tool down
        max_joint_decel=(6.0, 6.0, 6.0, 15.0, 15.0, 20.0),
        layout=CellLayout(
            line_height=0.75,
            half_stroke=0.45,
            nr_x=0.85,
            eos_x=1.40,
            vertical_top=0.95,
            vertical_bottom=0.55,
            box_size=(0.40, 0.40, 0.35),
        ),
        description="COMAU NS 12-class industrial arm, 12 kg payload, 1.85 m reach (default)",
    )


def _puma560() -> ArmSpec:
    # Motor-side figures of Armstrong et al. (1986) via Corke's Robotics Toolbox: gear ratios
    # (signs dropped), rotor inertias, viscous B and the mean of the ±Coulomb values. K_I and
    # the current limits are approximate (the published K_I range is 0.19–0.26 on joints 1–3).
    gears = (62.6111, 107.815, 53.7063, 76.0364, 71.923, 76.686)
    rotor = (200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6)
    b_motor = (1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6)
    tc_motor = (
        (0.395, 0.435),
        (0.126, 0.071),
        (0.132, 0.105),
        (11.2e-3, 16.9e-3),
        (9.26e-3, 14.5e-3),
        (3.96e-3, 10.5e-3),
    )
    k_i = (0.26, 0.26, 0.26, 0.09, 0.09, 0.09)
    limits = (10.0, 10.0, 10.0, 4.0, 4.0, 4.0)
    drives = tuple(
        DriveParams(g, k, lim, j) for g, k, lim, j in zip(gears, k_i, limits, rotor, strict=True)
    )
    friction = tuple(
        JointFriction(g * (tp + tn) / 2.0, b * g * g, 0.3 * g * (tp + tn) / 2.0)
        for g, b, (tp, tn) in zip(gears, b_motor, tc_motor, strict=True)
    )
    return ArmSpec(
        name="puma560",
        geometry=PUMA560,
        drives=drives,
        friction=friction,
        payload=Payload(1.5, (0.0, 0.0, 0.06), (0.002, 0.002, 0.001)),
        tool_length=0.12,
        tool_radius=0.03,
        home=(0.31, 0.89, -3.49, 0.0, -0.54, -2.84),  # TCP at (0.5, 0, 0.45) m, tool down
        max_joint_decel=(8.0, 8.0, 8.0, 20.0, 20.0, 20.0),
        layout=CellLayout(
            line_height=0.45,
            half_stroke=0.22,
            nr_x=0.40,
            eos_x=0.62,
            vertical_top=0.60,
            vertical_bottom=0.35,
            box_size=(0.20, 0.20, 0.18),
        ),
        description="Unimation PUMA 560, 2.5 kg payload, published dynamics (lighter variant)",
    )


COBOT6_KT = (0.09368, 0.09368, 0.09368, 0.09064, 0.09064, 0.09064)  # A per joint N·m


def _cobot6() -> ArmSpec:
    # Harmonic drives (ratio 100) with frameless servos; the current-to-torque figures are the
    # Kt of the real logs' conversion (A per joint N·m), so 1 A moves the joint by ~10.7 N·m.
    gear = 100.0
    rotor = (6e-5, 6e-5, 6e-5, 1.5e-5, 1.5e-5, 1.5e-5)
    limits = (25.0, 30.0, 20.0, 10.0, 10.0, 10.0)
    drives = tuple(
        DriveParams(gear, 1.0 / (kt * gear), lim, j)
        for kt, lim, j in zip(COBOT6_KT, limits, rotor, strict=True)
    )
    # Joint-side friction the controller's model does not hold (calibrated to the logs with
    # bench/sim_calibration.py): Coulomb and viscous of harmonic drives, a Stribeck breakaway,
    # and a position ripple at twice the gear ratio (the wave generator's two contact zones).
    cycles = 2.0 * gear
    friction = (
        JointFriction(8.0, 38.0, 2.4, 0.02, 0.4, cycles),
        JointFriction(10.0, 36.0, 3.0, 0.02, 0.4, cycles),
        JointFriction(9.0, 20.0, 2.7, 0.02, 0.4, cycles),
        JointFriction(8.0, 8.0, 2.4, 0.02, 0.15, cycles),
        JointFriction(8.0, 8.0, 2.4, 0.02, 0.15, cycles),
        JointFriction(7.5, 9.0, 2.2, 0.02, 0.15, cycles),
    )
    return ArmSpec(
        name="cobot6",
        geometry=COBOT6,
        drives=drives,
        friction=friction,
        payload=Payload(5.0, (0.0, 0.0, 0.06), (0.012, 0.012, 0.006)),
        tool_length=0.15,
        tool_radius=0.04,
        home=(0.0, 0.26, -0.02, 0.0, 1.33, 0.0),  # TCP at (0.7, 0, 0.35) m, tool down
        max_joint_decel=(6.0, 6.0, 6.0, 10.0, 10.0, 10.0),
        layout=CellLayout(
            line_height=0.35,
            half_stroke=0.30,
            nr_x=0.55,
            eos_x=0.85,
            vertical_top=0.50,
            vertical_bottom=0.25,
            box_size=(0.30, 0.30, 0.25),
        ),
        description=(
            "Doosan-class 6-axis cobot, 10 kg payload, 1.3 m reach; residues calibrated to "
            "real logs (friction the model misses)"
        ),
        # the real controller's model holds no friction at all (its current is flat at rest
        # and zero on the tool axis); its inertial data are those of a catalogue arm
        model_error=ModelError(
            link_mass_pct=8.0,
            link_inertia_pct=20.0,
            friction=FrictionModel.NONE,
            friction_error_pct=0.0,
        ),
        sensing=CurrentSensing(bandwidth_hz=300.0, noise_std=0.04, quantum=0.0001),
        ptp_span=(1.2, 0.8, 0.9, 1.2, 0.9, 1.5),
    )


ARM_SPECS: dict[str, ArmSpec] = {spec.name: spec for spec in (_ns12(), _puma560(), _cobot6())}


def arm_spec(name: str) -> ArmSpec:
    try:
        return ARM_SPECS[name]
    except KeyError:
        raise ConfigError(
            f"unknown arm {name!r} (known: {', '.join(sorted(ARM_SPECS))})", key="arm"
        ) from None
