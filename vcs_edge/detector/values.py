"""The plain values the detector takes and gives: a sample, a decision, the learned state, the
counters and the batch result. No behaviour beyond conversions."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

from vcs_edge.detector.motion import MotionState
from vcs_edge.detector.sensitivity import JointSensitivity, SensitivityState

if TYPE_CHECKING:
    import numpy as np


@dataclass(frozen=True, slots=True)
class Sample:
    """One control cycle: time (s), measured currents I and the feedforward currents I_DM of the
    controller's dynamic model (A)."""

    t: float
    measured: Sequence[float]
    feedforward: Sequence[float]
    adapt_request: bool = False
    """The paper's AdaptReq: start a learning and adaptation process."""
    cycle_start: bool = False
    """A work cycle starts at this sample (counts learning cycles)."""


class Decision(NamedTuple):
    """The outcome of one sample: the Collision vector and the per-joint diagnostics.

    A named tuple rather than a dataclass: one is built per sample, and a frozen dataclass's
    field-by-field ``object.__setattr__`` costs more than the rest of a joint's step.
    """

    t: float
    collision: tuple[bool, ...]
    residue: tuple[float, ...]
    """Signed R (A), eq. 1."""
    s_coll: tuple[float, ...]
    """The applied threshold α·S (A), eq. 17."""
    s_ident: tuple[float, ...]
    """The bias-estimation threshold (A), eq. 12."""
    m_err: tuple[float, ...]
    """m̂err (A), eqs. 8–9."""
    coll_bias: tuple[float, ...]
    """The applied Coll_bias (A), eq. 14 with its floor."""
    motion: tuple[MotionState, ...]
    sensitivity: SensitivityState
    bias_generation: int
    """Rises each time a set service applies a learned bias."""
    warming_up: bool
    """True during the warm-up after start, a gap or a restart: no test runs."""
    rejected: bool = False
    """The sample was refused (NaN, inf, wrong length, time not increasing)."""
    change: tuple[float, ...] = ()
    """The change of R tested by the change test (A), D16; empty without a change test."""
    s_change: tuple[float, ...] = ()
    """The change test's threshold α·(m̂err + Coll_bias) on it (A)."""
    change_bias: tuple[float, ...] = ()
    """The change test's applied Coll_bias (A)."""
    ratio: tuple[float, ...] = ()
    """Per joint, the largest |statistic|/threshold of the tests run on this sample (0: none)."""

    @property
    def any_collision(self) -> bool:
        return any(self.collision)

    @property
    def joints(self) -> tuple[int, ...]:
        """1-based joints that tripped."""
        return tuple(j + 1 for j, c in enumerate(self.collision) if c)


@dataclass(frozen=True, slots=True)
class DetectorState:
    """The learned sensitivity, a plain serialisable value (see :meth:`as_dict`)."""

    joints: tuple[JointSensitivity, ...]
    """The level test's bias block per joint (the paper's)."""
    bias_generation: int
    learning_interrupted: bool = False
    """Saved while a learning ran; restoring it resumes the bias applied before that learning."""
    change: tuple[JointSensitivity, ...] = ()
    """The change test's bias block per joint (D16); empty without a change test."""

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "bias_generation": self.bias_generation,
            "learning_interrupted": self.learning_interrupted,
            "joints": [_joint_dict(j) for j in self.joints],
        }
        if self.change:
            out["change"] = [_joint_dict(j) for j in self.change]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DetectorState:
        """Inverse of :meth:`as_dict`; raises KeyError (a missing key) or ValueError (a bad value).

        Strict, as a state file is input: no coercion (``"false"`` is no bool, ``true`` no
        number, ``1e400`` no counter), every number finite and ≥ 0, the generation below
        :data:`MAX_BIAS_GENERATION`."""
        _mapping(data, "state")
        generation = _integer(data["bias_generation"], "bias_generation")
        return cls(
            joints=tuple(_joint_from_dict(j) for j in _list(data["joints"], "joints")),
            bias_generation=generation,
            learning_interrupted=_bool(
                data.get("learning_interrupted", False), "learning_interrupted"
            ),
            change=tuple(_joint_from_dict(j) for j in _list(data.get("change", []), "change")),
        )


#: A bound far above any real count (one learning a second for 68 years) that keeps a corrupt
#: file's generation from overflowing the status frame's encoder or a C long.
MAX_BIAS_GENERATION = 2**31 - 1


def _mapping(v: object, name: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ValueError(f"{name} is {type(v).__name__}, expected an object")
    return v


def _list(v: object, name: str) -> list[Any]:
    if not isinstance(v, list):
        raise ValueError(f"{name} is {type(v).__name__}, expected a list")
    return v


def _bool(v: object, name: str) -> bool:
    if not isinstance(v, bool):  # JSON true/false only: "false" would read as True
        raise ValueError(f"{name} = {v!r} is not true or false")
    return v


def _integer(v: object, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"{name} = {v!r} is not an integer")
    if not 0 <= v <= MAX_BIAS_GENERATION:
        raise ValueError(f"{name} = {v} is outside 0..{MAX_BIAS_GENERATION}")
    return v


def _number(v: object, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{name} = {v!r} is not a number")
    try:
        x = float(v)
    except OverflowError:  # an integer beyond a float's range
        raise ValueError(f"{name} = {v} is not a finite value ≥ 0") from None
    if not math.isfinite(x) or x < 0:
        raise ValueError(f"{name} = {x!r} is not a finite value ≥ 0")
    return x


_JOINT_FLOATS = ("coll_bias", "coll0", "target", "coll_ident", "t_adapt")


def _joint_dict(j: JointSensitivity) -> dict[str, Any]:
    return {
        "coll_bias": j.coll_bias,
        "coll0": j.coll0,
        "target": j.target,
        "coll_ident": j.coll_ident,
        "t_adapt": j.t_adapt,
        "adapting": j.adapting,
        "learned": j.learned,
    }


def _joint_from_dict(j: object) -> JointSensitivity:
    j = _mapping(j, "joint")
    values = {k: _number(j[k], k) for k in _JOINT_FLOATS}
    return JointSensitivity(
        adapting=_bool(j["adapting"], "adapting"), learned=_bool(j["learned"], "learned"), **values
    )


@dataclass(frozen=True, slots=True)
class DetectorCounters:
    samples: int
    rejected: int
    gaps: int
    ignored_requests: int


@dataclass(frozen=True, slots=True)
class BatchResult:
    """Per-sample outputs of :meth:`Detector.run_batch` as arrays (N rows, n joints)."""

    t: np.ndarray[Any, Any]
    collision: np.ndarray[Any, Any]
    residue: np.ndarray[Any, Any]
    s_coll: np.ndarray[Any, Any]
    s_ident: np.ndarray[Any, Any]
    m_err: np.ndarray[Any, Any]
    coll_bias: np.ndarray[Any, Any]
    motion: np.ndarray[Any, Any]
    sensitivity: np.ndarray[Any, Any]
    bias_generation: np.ndarray[Any, Any]
    warming_up: np.ndarray[Any, Any]
    rejected: np.ndarray[Any, Any]
    change: np.ndarray[Any, Any]
    """(N, n), or (N, 0) without a change test (D16)."""
    s_change: np.ndarray[Any, Any]
    change_bias: np.ndarray[Any, Any]
    ratio: np.ndarray[Any, Any]

    @classmethod
    def from_decisions(cls, decisions: Sequence[Decision], n_joints: int) -> BatchResult:
        import numpy as np

        def col(name: str, dtype: Any, width: int = n_joints) -> np.ndarray[Any, Any]:
            return np.array([getattr(d, name) for d in decisions], dtype=dtype).reshape(
                len(decisions), width
            )

        # Without a change test its fields are empty; a rejected sample carries NaN there.
        width = n_joints if any(d.change for d in decisions) else 0

        return cls(
            t=np.array([d.t for d in decisions], dtype=float),
            collision=col("collision", bool),
            residue=col("residue", float),
            s_coll=col("s_coll", float),
            s_ident=col("s_ident", float),
            m_err=col("m_err", float),
            coll_bias=col("coll_bias", float),
            motion=np.array(
                [[m.value for m in d.motion] for d in decisions], dtype=np.int8
            ).reshape(len(decisions), n_joints),
            sensitivity=np.array([d.sensitivity.value for d in decisions], dtype=np.int8),
            bias_generation=np.array([d.bias_generation for d in decisions], dtype=np.int64),
            warming_up=np.array([d.warming_up for d in decisions], dtype=bool),
            rejected=np.array([d.rejected for d in decisions], dtype=bool),
            change=col("change", float, width),
            s_change=np.array(
                [d.s_change or (math.nan,) * width for d in decisions], dtype=float
            ).reshape(len(decisions), width),
            change_bias=np.array(
                [d.change_bias or (math.nan,) * width for d in decisions], dtype=float
            ).reshape(len(decisions), width),
            ratio=col("ratio", float),
        )
