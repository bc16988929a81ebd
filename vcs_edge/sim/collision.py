"""Collision fixtures: a box of a given material placed in the path, or a force ramp on the flange.

The box's contact is MuJoCo's soft contact, set per material in physical units: a stiffness in
N/m and a damping ratio. MuJoCo's contact spring lives in constraint space (an acceleration
per metre), so the N/m figure is converted with the effective mass of the planned contact
(the arm's along the contact normal, in series with the box's when the box can move away):
k = K / m_eff (``rigid`` is MuJoCo's hard contact instead, time constant 4 ms). The
impedance ramp of ``solimp`` makes the contact progressive over its first
millimetres (the crush of a box wall, the squeeze of foam), and its low plateau keeps the
rigid-constraint share of the contact small, so the force is the material's spring and
damper, not MuJoCo's hard constraint.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from vcs_edge.errors import ConfigError


class Material(Enum):
    RIGID = "rigid"
    CARDBOARD = "cardboard"
    POLYSTYRENE = "polystyrene"
    FOAM = "foam"


class Position(Enum):
    """Where the obstacle sits: near the robot base, or near the edge of the workspace."""

    NR = "NR"
    EOS = "EOS"


@dataclass(frozen=True)
class MaterialParams:
    stiffness: float | None  # N/m once fully engaged; None = MuJoCo's hard contact (steel)
    damping_ratio: float  # of the contact spring with the effective mass
    solimp: tuple[float, float, float]  # MuJoCo impedance: at first touch, plateau, ramp width (m)
    mass: float | None  # kg of the box; None = fixed to the cell (does not move)
    friction: float  # sliding friction against the tool and its support


MATERIALS: dict[Material, MaterialParams] = {
    # a steel fixture bolted to the cell: the hardest contact MuJoCo integrates at 1 kHz
    Material.RIGID: MaterialParams(None, 1.0, (0.95, 0.99, 0.001), None, 0.3),
    # the paper's "cardboard box of about 15 kg": a filled box sliding on its support; the
    # contact engages over the first 6 mm (the box wall)
    Material.CARDBOARD: MaterialParams(30.0e3, 0.3, (0.002, 0.05, 0.006), 15.0, 0.5),
    # a stack of polystyrene boards: light, its surface a little stiffer than cardboard's
    Material.POLYSTYRENE: MaterialParams(45.0e3, 0.3, (0.002, 0.05, 0.004), 3.0, 0.5),
    # a stack of foam rubber: soft and progressive over 4 cm of squeeze
    Material.FOAM: MaterialParams(4.0e3, 0.3, (0.002, 0.05, 0.04), 4.0, 0.8),
}


def parse_material(text: str) -> Material:
    try:
        return Material(text.lower())
    except ValueError:
        known = ", ".join(m.value for m in Material)
        raise ConfigError(f"unknown material {text!r} (known: {known})", key="material") from None


def parse_position(text: str) -> Position:
    try:
        return Position(text.upper())
    except ValueError:
        raise ConfigError(f"unknown position {text!r} (known: NR, EOS)", key="position") from None


@dataclass(frozen=True)
class Obstacle:
    """A box resting on a pedestal, brought into the cell at ``insert_time``.

    Before that it does not exist for the physics (no contacts, no gravity), so the learning
    cycles run free, like the paper's experiments where the box is put in the path during the
    motion.
    """

    material: Material
    center: tuple[float, float, float]  # m, box centre in the base frame
    size: tuple[float, float, float]  # m, full edge lengths
    insert_time: float  # s
    contact_point: tuple[float, float, float]  # m, planned TCP position at first touch
    normal: tuple[float, float, float]  # unit vector: the direction the tool pushes the box
    contact_points: int  # MuJoCo contact points of the planned touch (2: tool side, 4: tool end)
    mass: float | None = None  # kg; None = the material's default

    @property
    def params(self) -> MaterialParams:
        return MATERIALS[self.material]

    @property
    def box_mass(self) -> float | None:
        return self.mass if self.mass is not None else self.params.mass


@dataclass(frozen=True)
class ForceRamp:
    """A force on the TCP growing linearly from ``start_time`` (benchmark: smallest force seen)."""

    start_time: float  # s
    rate: float  # N/s
    max_force: float  # N, the ramp holds here
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)  # unit vector, base frame

    def force(self, t: float) -> float:
        if t <= self.start_time:
            return 0.0
        return min(self.max_force, self.rate * (t - self.start_time))
