"""Named scenario presets mirroring the paper's experiments (Section 6), and their overrides.

Every collision preset runs cycles of 3 s and brings the obstacle in at the start of the fourth
cycle, so that three collision-free cycles come first for learning, as in the paper; the
contact falls mid-stroke of that cycle's first move, in the constant-velocity phase.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any, TypeVar

from vcs_edge.errors import ConfigError
from vcs_edge.sim.arms import ArmSpec, arm_spec
from vcs_edge.sim.collision import (
    ForceRamp,
    Material,
    Obstacle,
    Position,
    parse_material,
    parse_position,
)
from vcs_edge.sim.params import (
    FrictionModel,
    ModelError,
    Profile,
    RobotEffects,
    SimTiming,
    StopCategory,
    StopReaction,
    ThermalDrift,
)
from vcs_edge.sim.run_config import SimConfig
from vcs_edge.sim.trajectory import Dwell, JointMove, LinearMove, Program
from vcs_edge.values import REQUIRED, Rule, Spec, convert

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

DWELL = 0.3  # s, at each end of a stroke
STROKE = 1.2  # s, one linear stroke
PLACE_STROKE = 0.5  # s, the short vertical approach of pick-and-place
TRANSFER = 1.2  # s, pick-and-place joint-space transfer
PTP_MOVES = 5  # random targets of random-ptp, then back to the start
PTP_MOVE = (4.0, 6.0)  # s, range of a random move's duration
PTP_DWELL = (1.5, 3.0)  # s, range of the standstill before each move
PTP_GRID = 0.02  # s: segment times are whole multiples (whole periods at 50…1000 Hz)
PTP_CYCLE = 42.0  # s, the whole random-ptp program (the random times are scaled to it)


class Motion(Enum):
    LEFT_RIGHT = "left-right"  # linear, along y in a plane parallel to the floor
    TOP_BOTTOM = "top-bottom"  # linear, down a vertical line
    PICK_AND_PLACE = "pick-and-place"
    RANDOM_PTP = "random-ptp"  # random point-to-point joint moves, no repeating cycle


class Fixture(Enum):
    NONE = "none"
    BOX = "box"
    FORCE_RAMP = "force-ramp"


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    motion: Motion
    position: Position = Position.NR
    fixture: Fixture = Fixture.BOX
    material: Material = Material.CARDBOARD
    collision_cycle: int = 3  # 0-based: the fourth cycle
    cycles: int = 5  # default duration, in cycles
    payload_error_pct: float = 0.0
    thermal: ThermalDrift = field(default_factory=lambda: ThermalDrift(enabled=False))
    paper: str = ""  # which experiment of the paper it mirrors


def _paper(name: str, motion: Motion, position: Position, table: str) -> Scenario:
    return Scenario(
        name=name,
        description=f"{motion.value} linear move, 15 kg cardboard box {position.value}",
        motion=motion,
        position=position,
        paper=table,
    )


def _materials(material: Material, table: str) -> Scenario:
    return Scenario(
        name=f"paper-materials-{material.value}",
        description=f"top-bottom onto a {material.value} stack near the base",
        motion=Motion.TOP_BOTTOM,
        position=Position.NR,
        material=material,
        paper=table,
    )


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        _paper("paper-left-right-eos", Motion.LEFT_RIGHT, Position.EOS, "Tables 1-2, l→r EOS"),
        _paper("paper-left-right-nr", Motion.LEFT_RIGHT, Position.NR, "Tables 1-2, l→r NR"),
        _paper("paper-top-bottom-eos", Motion.TOP_BOTTOM, Position.EOS, "Tables 1-2, t→b EOS"),
        _paper("paper-top-bottom-nr", Motion.TOP_BOTTOM, Position.NR, "Tables 1-2, t→b NR"),
        _materials(Material.CARDBOARD, "Tables 3-4, paper and cardboard"),
        _materials(Material.POLYSTYRENE, "Tables 3-4, polystyrene"),
        _materials(Material.FOAM, "Tables 3-4, foam rubber"),
        Scenario(
            name="paper-left-right-rigid",
            description="left-right linear move into a rigid fixture near the base",
            motion=Motion.LEFT_RIGHT,
            material=Material.RIGID,
            paper="(beyond the paper) a stiff collision",
        ),
        Scenario(
            name="soak",
            description="collision-free left-right cycles for an hour from a cold start",
            motion=Motion.LEFT_RIGHT,
            fixture=Fixture.NONE,
            cycles=1200,
            thermal=ThermalDrift(enabled=True),
            paper="Section 4: slow variations (warm-up) the adaptation must follow",
        ),
        Scenario(
            name="pick-and-place",
            description="collision-free pick-and-place cycle (joint transfers, linear approaches)",
            motion=Motion.PICK_AND_PLACE,
            fixture=Fixture.NONE,
        ),
        Scenario(
            name="payload-error-small",
            description="collision-free left-right, payload declared 10 % heavy",
            motion=Motion.LEFT_RIGHT,
            fixture=Fixture.NONE,
            payload_error_pct=10.0,
            paper="Remark 1: imprecise payload self-identification (must not alarm)",
        ),
        Scenario(
            name="payload-error-large",
            description="collision-free left-right, payload not declared at all (-100 %)",
            motion=Motion.LEFT_RIGHT,
            fixture=Fixture.NONE,
            payload_error_pct=-100.0,
            paper="Remark 1: totally wrong declaration (an alarm is the expected outcome)",
        ),
        Scenario(
            name="random-ptp",
            description="collision-free random point-to-point joint moves (commissioning run)",
            motion=Motion.RANDOM_PTP,
            fixture=Fixture.NONE,
            cycles=1,
            paper="(beyond the paper) real cobot logs: random motion, no repeating cycle",
        ),
        Scenario(
            name="force-ramp",
            description="left-right with a force ramp on the TCP from mid-stroke of cycle 4",
            motion=Motion.LEFT_RIGHT,
            fixture=Fixture.FORCE_RAMP,
            paper="benchmark: smallest contact force detected",
        ),
    )
}


def list_scenarios() -> list[Scenario]:
    return [SCENARIOS[name] for name in sorted(SCENARIOS)]


def scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(
            f"unknown scenario {name!r} (see --list-scenarios)", key="scenario"
        ) from None


# -- programs and fixture placement -------------------------------------------------------


def _line_x(arm: ArmSpec, position: Position) -> float:
    return arm.layout.nr_x if position is Position.NR else arm.layout.eos_x


_NO_FIXTURE = (Motion.PICK_AND_PLACE, Motion.RANDOM_PTP)  # programs with no obstacle placement


def random_ptp_program(
    arm: ArmSpec, seed: int, profile: Profile = Profile.SMOOTH, moves: int = PTP_MOVES
) -> Program:
    """Random joint-space point-to-point moves of all joints from home, and back to home.

    Each move goes to home + U(−1, 1)·``arm.ptp_span`` (inside the joint ranges), all joints in
    sync, with the time law ``profile`` (by default the jerk-limited ``smooth`` law: sin²
    acceleration pulses over the first and last 36 % of the move and a cruise between, the
    shape of the real cobot's moves), a random duration and a random dwell before it,
    like a commissioning run of random motions. The program ends where it started, so it can
    also repeat; its times are scaled so that it lasts :data:`PTP_CYCLE` s whatever the seed.
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    home = np.asarray(arm.home, dtype=float)
    span = np.asarray(arm.ptp_span, dtype=float)
    lo = np.array([link.q_range[0] for link in arm.geometry.links]) + 0.05
    hi = np.array([link.q_range[1] for link in arm.geometry.links]) - 0.05

    targets, times = [], []
    for k in range(moves + 1):
        step = rng.uniform(-1.0, 1.0, span.size) * span
        targets.append(home if k == moves else np.clip(home + step, lo, hi))
        times += [float(rng.uniform(*PTP_DWELL)), float(rng.uniform(*PTP_MOVE))]
    scale = PTP_CYCLE / sum(times)
    grid = [round(x * scale / PTP_GRID) * PTP_GRID for x in times]
    grid[-2] += PTP_CYCLE - sum(grid)  # the last dwell takes the rounding
    segments: list[Dwell | JointMove] = []
    for k, target in enumerate(targets):
        segments.append(Dwell(grid[2 * k]))
        segments.append(JointMove(tuple(target.tolist()), grid[2 * k + 1], profile))
    return Program(name=f"random-ptp-{seed}", start=tuple(home.tolist()), segments=tuple(segments))


def _stroke_program(
    name: str, start: tuple[float, float, float], end: tuple[float, float, float], profile: Profile
) -> Program:
    """A linear stroke from ``start`` to ``end`` and back, with a dwell before each way."""
    return Program(
        name=name,
        start=start,
        segments=(
            Dwell(DWELL),
            LinearMove(end, STROKE, profile),
            Dwell(DWELL),
            LinearMove(start, STROKE, profile),
        ),
    )


def program_for(
    arm: ArmSpec, motion: Motion, position: Position, profile: Profile, program_seed: int = 0
) -> Program:
    if motion is Motion.RANDOM_PTP:
        return random_ptp_program(arm, program_seed, profile)
    lay = arm.layout
    x = _line_x(arm, position)
    if motion is Motion.LEFT_RIGHT:
        left = (x, lay.half_stroke, lay.line_height)
        right = (x, -lay.half_stroke, lay.line_height)
        return _stroke_program(f"left-right-{position.value}", left, right, profile)
    if motion is Motion.TOP_BOTTOM:
        top = (x, 0.0, lay.vertical_top)
        bottom = (x, 0.0, lay.vertical_bottom)
        return _stroke_program(f"top-bottom-{position.value}", top, bottom, profile)
    # pick-and-place between two stations left and right, 0.15 m approach strokes
    x_mid = (lay.nr_x + lay.eos_x) / 2.0
    approach = 0.15
    pick_up = (x_mid, lay.half_stroke, lay.line_height)
    pick = (x_mid, lay.half_stroke, lay.line_height - approach)
    place_up = (x_mid, -lay.half_stroke, lay.line_height)
    place = (x_mid, -lay.half_stroke, lay.line_height - approach)
    return Program(
        name="pick-and-place",
        start=pick_up,
        segments=(
            LinearMove(pick, PLACE_STROKE, profile),
            Dwell(DWELL),
            LinearMove(pick_up, PLACE_STROKE, profile),
            JointMove(place_up, TRANSFER, Profile.QUINTIC),
            LinearMove(place, PLACE_STROKE, profile),
            Dwell(DWELL),
            LinearMove(place_up, PLACE_STROKE, profile),
            JointMove(pick_up, TRANSFER, Profile.QUINTIC),
        ),
    )


def _contact_time_in_cycle() -> float:
    """Mid-stroke of the first linear move: the cruise phase of a trapezoidal profile."""
    return DWELL + STROKE / 2.0


def obstacle_for(
    arm: ArmSpec,
    motion: Motion,
    position: Position,
    material: Material,
    insert_time: float,
    box_mass: float | None,
) -> Obstacle:
    lay = arm.layout
    sx, sy, sz = lay.box_size
    x = _line_x(arm, position)
    if motion is Motion.LEFT_RIGHT:
        # the tool sweeps −y; the box's +y face meets the tool's side at y = 0, and the box top
        # is half a tool length above the TCP, so the lower half of the tool strikes it
        top = lay.line_height + arm.tool_length / 2.0
        center = (x, -arm.tool_radius - sy / 2.0, top - sz / 2.0)
        touch, normal, face = (x, 0.0, lay.line_height), (0.0, -1.0, 0.0), 2
    elif motion is Motion.TOP_BOTTOM:
        # the TCP comes down onto the box's top face at the middle of the stroke
        top = (lay.vertical_top + lay.vertical_bottom) / 2.0
        center = (x, 0.0, top - sz / 2.0)
        touch, normal, face = (x, 0.0, top), (0.0, 0.0, -1.0), 4
    else:
        raise ConfigError("pick-and-place has no obstacle placement", key="fixture")
    return Obstacle(material, center, (sx, sy, sz), insert_time, touch, normal, face, box_mass)


# -- overrides ------------------------------------------------------------------------------

Parser = Callable[[str, Any], Any]
_Record = TypeVar("_Record", bound="DataclassInstance")  # one of the sim's parameter records


def _checked(kind: Any, **rule: Any) -> Parser:
    """An override's parser: the shared value check, also taking command-line words."""

    def parse(key: str, value: Any) -> Any:
        return convert(Spec(key, kind, False, False, REQUIRED, Rule(**rule)), value, text=True)

    return parse


def _as_material(key: str, value: Any) -> Material:
    return value if isinstance(value, Material) else parse_material(str(value))


def _as_position(key: str, value: Any) -> Position:
    return value if isinstance(value, Position) else parse_position(str(value))


_as_str = _checked(str)
_as_bool = _checked(bool)
_as_float = _checked(float)
_as_int = _checked(int)


# key -> (help text, parser). The CLI takes each as --set KEY=VALUE; the common ones also have
# their own flags.
OVERRIDES: dict[str, tuple[str, Parser]] = {
    "arm": ("arm model: ns12 (default), puma560 or cobot6", _as_str),
    "program_seed": ("seed of the random-ptp program's targets and times (default 0)", _as_int),
    "material": ("obstacle material: rigid, cardboard, polystyrene, foam", _as_material),
    "position": ("obstacle and line position: NR or EOS", _as_position),
    "collision": ("false: no obstacle nor force ramp (collision-free run)", _as_bool),
    "collision_cycle": (
        "0-based cycle in which the obstacle appears (default 3)",
        _checked(int, ge=0),
    ),
    "box_mass": ("obstacle mass in kg (default per material)", _as_float),
    "force_ramp": ("true: a force ramp on the TCP instead of a box", _as_bool),
    "force_ramp_rate": ("force ramp slope, N/s (default 200)", _checked(float, gt=0)),
    "force_ramp_max": ("force ramp plateau, N (default 500)", _checked(float, gt=0)),
    "payload_error_pct": ("declared payload mass error, % of the actual", _as_float),
    "payload_mass": ("actual payload mass, kg", _checked(float, ge=0)),
    "link_mass_error_pct": ("controller model: link mass error bound, %", _as_float),
    "link_inertia_error_pct": ("controller model: link inertia error bound, %", _as_float),
    "friction_model": ("controller model friction: modelled or none", _checked(FrictionModel)),
    "friction_error_pct": ("controller model friction error, % of the true cold value", _as_float),
    "model_seed": ("seed of the controller model's per-link errors", _as_int),
    "perfect_model": ("true: the controller model equals the plant", _as_bool),
    "noise_std": ("current sensor noise, A (1 sigma)", _checked(float, ge=0)),
    "quantum": ("current quantisation step, A (0 = none)", _checked(float, ge=0)),
    "current_bandwidth_hz": ("current-loop bandwidth, Hz", _checked(float, gt=0)),
    "drift": ("thermal drift of friction on/off", _as_bool),
    "drift_time_constant": ("thermal warm-up time constant, s", _checked(float, gt=0)),
    "warm_start": ("warm-up already done at t = 0, s", _as_float),
    "stribeck": ("Stribeck breakaway friction on/off", _as_bool),
    "plant_friction_scale": (
        "true friction × the arm's nominal (the model errs on top)",
        _checked(float, ge=0),
    ),
    "profile": (
        "move time law: trapezoid, quintic or smooth (default trapezoid; random-ptp: smooth)",
        _checked(Profile),
    ),
    "stop_category": ("stop category: 0 or 1", _checked(int, ge=0, le=1)),
    "ignore_stop": ("true: record stop requests but keep moving", _as_bool),
    "physics_hz": ("physics integration rate, Hz (default 1000)", _as_float),
}


def _overridden(base: _Record, values: dict[str, Any], **key_of: str) -> _Record:
    """``base`` with each field named in ``key_of`` set to its override's value, where given."""
    return dataclasses.replace(base, **{f: values[k] for f, k in key_of.items() if k in values})


def build_config(
    name: str, *, seed: int = 0, rate_hz: float = 1000.0, **overrides: Any
) -> SimConfig:
    """The SimConfig of preset ``name`` with ``overrides`` (keys of :data:`OVERRIDES`)."""
    sc = scenario(name)
    unknown = sorted(set(overrides) - set(OVERRIDES))
    if unknown:
        raise ConfigError(
            f"unknown override {unknown[0]!r} (known: {', '.join(sorted(OVERRIDES))})"
        )
    values: dict[str, Any] = {
        key: OVERRIDES[key][1](key, raw) for key, raw in overrides.items() if raw is not None
    }
    arm = arm_spec(values.get("arm", "ns12"))
    position = values.get("position", sc.position)
    material = values.get("material", sc.material)
    # the paper's programs run trapezoids (COMAU linear moves); random-ptp mirrors the real
    # cobot's jerk-limited joint moves
    default_profile = Profile.SMOOTH if sc.motion is Motion.RANDOM_PTP else Profile.TRAPEZOID
    profile = values.get("profile", default_profile)
    program = program_for(arm, sc.motion, position, profile, values.get("program_seed", 0))
    cycle = program.cycle_time

    fixture = sc.fixture
    if values.get("force_ramp") is True:
        fixture = Fixture.FORCE_RAMP
    if values.get("force_ramp") is False and fixture is Fixture.FORCE_RAMP:
        fixture = Fixture.BOX
    if "material" in values and fixture is Fixture.NONE and sc.motion not in _NO_FIXTURE:
        fixture = Fixture.BOX
    if values.get("collision") is False:
        fixture = Fixture.NONE
    if fixture is not Fixture.NONE and sc.motion in _NO_FIXTURE:
        raise ConfigError(f"{sc.motion.value} has no collision fixture", key="collision")
    collision_cycle = values.get("collision_cycle", sc.collision_cycle)
    obstacle = None
    ramp = None
    if fixture is Fixture.BOX:
        obstacle = obstacle_for(
            arm, sc.motion, position, material, collision_cycle * cycle, values.get("box_mass")
        )
    elif fixture is Fixture.FORCE_RAMP:
        rate = values.get("force_ramp_rate", 200.0)
        peak = values.get("force_ramp_max", 500.0)
        # opposing the motion at mid-stroke: +y for the left→right stroke, up for top→bottom
        direction = (0.0, 1.0, 0.0) if sc.motion is Motion.LEFT_RIGHT else (0.0, 0.0, 1.0)
        ramp = ForceRamp(collision_cycle * cycle + _contact_time_in_cycle(), rate, peak, direction)

    error = ModelError.perfect() if values.get("perfect_model") else arm.model_error
    error = _overridden(
        dataclasses.replace(error, payload_error_pct=sc.payload_error_pct),  # the preset's
        values,
        payload_error_pct="payload_error_pct",
        link_mass_pct="link_mass_error_pct",
        link_inertia_pct="link_inertia_error_pct",
        friction="friction_model",
        friction_error_pct="friction_error_pct",
        seed="model_seed",
    )
    thermal = _overridden(
        sc.thermal,
        values,
        enabled="drift",
        time_constant="drift_time_constant",
        warm_start="warm_start",
    )
    sensing = _overridden(
        arm.sensing,
        values,
        noise_std="noise_std",
        quantum="quantum",
        bandwidth_hz="current_bandwidth_hz",
    )
    category = values.get("stop_category", 0)
    stop = StopReaction(category=StopCategory(category), ignore=values.get("ignore_stop", False))
    payload = arm.payload
    if "payload_mass" in values:
        payload = dataclasses.replace(payload, mass=values["payload_mass"])
    timing = SimTiming(rate_hz=rate_hz, physics_hz=values.get("physics_hz", 1000.0))
    timing.substeps()  # validates the rate pair now, with a clear message
    return SimConfig(
        program=program,
        arm=arm.name,
        timing=timing,
        sensing=sensing,
        effects=RobotEffects(
            thermal=thermal,
            stribeck=values.get("stribeck", True),
            friction_scale=values.get("plant_friction_scale", 1.0),
        ),
        model_error=error,
        stop=stop,
        payload=payload,
        obstacle=obstacle,
        force_ramp=ramp,
        seed=seed,
    )


def default_duration(name: str) -> float:
    """Seconds of a preset's default run: its ``cycles`` program cycles."""
    sc = scenario(name)
    if sc.motion is Motion.PICK_AND_PLACE:
        cycle = 4 * PLACE_STROKE + 2 * DWELL + 2 * TRANSFER
    elif sc.motion is Motion.RANDOM_PTP:
        cycle = PTP_CYCLE
    else:
        cycle = 2 * DWELL + 2 * STROKE
    return sc.cycles * cycle


def planned_contact(name: str) -> float | None:
    """Planned first-contact time of a preset (s), or None for a collision-free one.

    The tool meets the box (or the force ramp starts) mid-stroke of the first move of the
    collision cycle; the simulated first contact falls within one physics step of this.
    """
    sc = scenario(name)
    if sc.fixture is Fixture.NONE:
        return None
    return sc.collision_cycle * default_duration(name) / sc.cycles + _contact_time_in_cycle()
