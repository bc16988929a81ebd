"""Mapping spec: which DBC signal carries which joint value, and loading a DBC.

The DBC says how bits become physical values; the spec says what those values mean for vcs-edge
(joint index, measured or feedforward, cycle counter, armed, cycle start) and how a physical value
becomes amperes (``SignalRef.scale``). The spec is checked against the DBC when a
:class:`~vcs_edge.frames.codec.Codec` is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database.can import Database
from cantools.database.errors import Error as CantoolsError

from vcs_edge.errors import ConfigError

MAX_JOINTS = 16  # the stop frame's JointMask has 16 bits

# Names in configs/vcs_edge.dbc (the default protocol).
DEFAULT_JOINTS_PER_FRAME = 3  # 3 × 14 bits, the CRC byte and the counter: 8 bytes
DEFAULT_MAX_JOINTS = 12


@dataclass(frozen=True, slots=True)
class SignalRef:
    """One DBC signal: ``message`` and ``signal`` names, and the factor from the DBC physical
    value to vcs-edge units (amperes for currents). A negative ``scale`` flips the sign, e.g. for
    a joint whose drive counts the other way round; for CiA 402 ‰ values it is
    ``rated_current_A / 1000``."""

    message: str
    signal: str
    scale: float = 1.0


@dataclass(frozen=True, slots=True)
class CodecSpec:
    """Where the per-cycle values live.

    ``measured[j]`` and ``feedforward[j]`` are joint ``j`` (0-based). ``cycle_counters`` is
    either empty (pair frames by time window) or has exactly one counter signal for every
    message that takes part in a cycle (all counters of one width). ``armed`` and
    ``cycle_start`` are optional; any non-zero value reads as true. Without ``armed`` every
    sample is armed; without ``cycle_start`` no sample is a cycle start.
    """

    measured: tuple[SignalRef, ...]
    feedforward: tuple[SignalRef, ...]
    cycle_counters: tuple[SignalRef, ...] = ()
    armed: SignalRef | None = None
    cycle_start: SignalRef | None = None


def default_spec(n_joints: int, *, signs: tuple[int, ...] | None = None) -> CodecSpec:
    """The spec for ``configs/vcs_edge.dbc`` with ``n_joints`` joints (1..12).

    ``signs`` (one ±1 per joint) flips joints whose current sign convention differs from the
    model's. Messages beyond the last used joint are not part of the cycle, so a 6-joint robot
    needs VCS_MeasCurrent1..2 and VCS_FfCurrent1..2 only.
    """
    if not 1 <= n_joints <= DEFAULT_MAX_JOINTS:
        raise ConfigError(
            f"the default protocol carries 1..{DEFAULT_MAX_JOINTS} joints, got {n_joints}",
            key="joints",
        )
    if signs is None:
        signs = (1,) * n_joints
    if len(signs) != n_joints or any(s not in (1, -1) for s in signs):
        raise ConfigError(
            f"signs must be {n_joints} values of +1 or -1, got {signs!r}", key="signs"
        )
    n_frames = -(-n_joints // DEFAULT_JOINTS_PER_FRAME)
    measured = tuple(
        SignalRef(_default_frame("VCS_MeasCurrent", j), f"I_J{j + 1}", float(signs[j]))
        for j in range(n_joints)
    )
    feedforward = tuple(
        SignalRef(_default_frame("VCS_FfCurrent", j), f"Iff_J{j + 1}", float(signs[j]))
        for j in range(n_joints)
    )
    counters = tuple(
        SignalRef(f"{prefix}{k + 1}", "CycleCounter")
        for prefix in ("VCS_MeasCurrent", "VCS_FfCurrent")
        for k in range(n_frames)
    )
    return CodecSpec(
        measured=measured,
        feedforward=feedforward,
        cycle_counters=counters,
        armed=SignalRef("VCS_FfCurrent1", "Armed"),
        cycle_start=SignalRef("VCS_FfCurrent1", "CycleStart"),
    )


def _default_frame(prefix: str, joint: int) -> str:
    return f"{prefix}{joint // DEFAULT_JOINTS_PER_FRAME + 1}"


def load_database(path: str | Path) -> Database:
    """Load a DBC file strictly (overlapping or oversized signals are errors).

    Raises :class:`ConfigError` naming the file (and the line, when the parser knows it).
    """
    path = Path(path)
    try:
        db = cantools.database.load_file(path, database_format="dbc", strict=True)
    except FileNotFoundError as exc:
        raise ConfigError("DBC file not found", path=str(path)) from exc
    except OSError as exc:
        raise ConfigError(f"cannot read DBC file: {exc.strerror}", path=str(path)) from exc
    except CantoolsError as exc:
        cause = exc.__cause__ or exc
        line = getattr(cause, "line", None)
        raise ConfigError(
            f"not a valid DBC file: {cause}",
            path=str(path),
            line=line if isinstance(line, int) else None,
        ) from exc
    if not isinstance(db, Database):
        raise ConfigError("not a CAN database", path=str(path))
    return db
