"""What learning did, per joint: the learned Coll_ident, the bias the detector applies and which
value decided it (for replay, demo, ``vcs-edge events`` and ``vcs-edge state show``).

The detector applies, per joint, Coll_bias of eq. 14 (Coll_bias0 until a set service, Remark 3),
raised to the committed Coll_ident by the bias guard (D6, ``bias_guard: committed_ident``, once
learned) and to ``coll_bias_floor_a``; docs/detector.md. This module does not apply that rule: it
reads the applied value from a :class:`~vcs_edge.detector.Decision` (``coll_bias``) and only
compares it with the candidates to name the one that decided. Without a decision (a state file)
the applied value is the largest candidate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from vcs_edge.detector import BiasGuard, DetectorParams, DetectorState


class BiasSource(Enum):
    """Which value is the applied Coll_bias of a joint."""

    COLL_BIAS0 = "coll_bias0"
    """Nothing learned yet: the configured Coll_bias0 (Remark 3)."""
    LEARNED = "learned"
    """The learned Coll_bias of eq. 14."""
    GUARD = "guard"
    """The committed Coll_ident, above eq. 14's value (the bias guard, D6)."""
    FLOOR = "floor"
    """``coll_bias_floor_a``: what was learned is below the floor."""


@dataclass(frozen=True, slots=True)
class JointLearning:
    joint: int
    """1-based."""
    learned: bool
    coll_ident: float
    """The committed Coll_ident (A)."""
    coll_bias: float
    """Coll_bias of eq. 14, before guard and floor (A): the state file's ``coll_bias``."""
    applied: float
    """The bias S_coll is built on, after guard and floor (A)."""
    floor: float
    decided_by: BiasSource

    def as_json(self) -> dict[str, object]:
        return {
            "joint": self.joint,
            "learned": self.learned,
            "coll_ident": round(self.coll_ident, 6),
            "coll_bias": round(self.coll_bias, 6),
            "applied": round(self.applied, 6),
            "floor": self.floor,
            "decided_by": self.decided_by.value,
        }

    @classmethod
    def from_json(cls, doc: dict[str, object]) -> JointLearning:
        """Inverse of :meth:`as_json` (an event file's ``learning``, a demo's ``set`` line)."""
        return cls(
            int(doc["joint"]),  # type: ignore[call-overload]
            bool(doc["learned"]),
            float(doc["coll_ident"]),  # type: ignore[arg-type]
            float(doc["coll_bias"]),  # type: ignore[arg-type]
            float(doc["applied"]),  # type: ignore[arg-type]
            float(doc["floor"]),  # type: ignore[arg-type]
            BiasSource(doc["decided_by"]),
        )


def joint_learning(
    state: DetectorState,
    params: DetectorParams,
    applied: Sequence[float] | None = None,
    change: bool = False,
) -> tuple[JointLearning, ...]:
    """Per joint of ``state``: what was learned and which value the detector applies.

    ``change``: the change test's bias blocks (``state.change``, D16) instead of the level
    test's; empty where the state has none. ``applied``: the last sample's ``Decision.coll_bias``
    (or ``change_bias``), when there is one."""
    blocks = state.change if change else state.joints
    n = len(blocks)
    if not n:
        return ()
    floor = params.per_joint(n)[1]
    guard = params.bias_guard is BiasGuard.COMMITTED_IDENT
    out = []
    for j, s in enumerate(blocks):
        raw = s.coll_bias
        guarded = s.coll_ident if guard and s.learned else -1.0
        value = max(raw, guarded, floor[j]) if applied is None else applied[j]
        if value == raw or value != value:  # NaN: no sample tested yet
            source = BiasSource.LEARNED if s.learned else BiasSource.COLL_BIAS0
        elif value == guarded:
            source = BiasSource.GUARD
        elif value == floor[j]:
            source = BiasSource.FLOOR
        else:  # a value none of the state's: the state is older than the decision
            source = BiasSource.LEARNED if s.learned else BiasSource.COLL_BIAS0
        out.append(JointLearning(j + 1, s.learned, s.coll_ident, raw, value, floor[j], source))
    return tuple(out)


def learning_table(
    joints: Sequence[JointLearning], peaks: Sequence[float] | None = None
) -> list[str]:
    """The per-joint lines a person reads (replay, demo, events, state show); ``peaks``: the
    peak ratio |statistic|/threshold per joint of a replay, as one more column."""
    peak_head = f"  {'peak ratio':>10}" if peaks is not None else ""
    lines = [
        f"  {'joint':>5}  {'Coll_ident':>10}  {'Coll_bias':>9}  {'applied':>8}{peak_head}"
        "  decided by"
    ]
    for k, jl in enumerate(joints):
        why = {
            BiasSource.COLL_BIAS0: "Coll_bias0 (nothing learned)",
            BiasSource.LEARNED: "learned Coll_bias (eq. 14)",
            BiasSource.GUARD: "committed Coll_ident (bias guard)",
            BiasSource.FLOOR: f"floor coll_bias_floor_a = {jl.floor:g} A",
        }[jl.decided_by]
        peak = f"  {peaks[k]:>10.3f}" if peaks is not None else ""
        lines.append(
            f"  {jl.joint:>5}  {jl.coll_ident:>10.4f}  {jl.coll_bias:>9.4f}  {jl.applied:>8.4f}"
            f"{peak}  {why}"
        )
    return lines


__all__ = ["BiasSource", "JointLearning", "joint_learning", "learning_table"]
