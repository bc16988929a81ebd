"""Detector parameters, with units, defaults and the paper's reference for each.

Every value is in physical units (s, Hz, A, A/s, A/s²), so results do not depend on the sample
rate. Where the paper gives no value, the default is a choice of this project; ``docs/detector.md``
records the data behind each one. ``PAPER_LITERAL`` is the literal reading of the paper, kept so
that benchmarks can show what each deviation buys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from typing import Any

from vcs_edge.errors import ConfigError
from vcs_edge.values import Spec, check, checked_field, convert, specs

PerJoint = float | tuple[float, ...]


def _param(default: Any, **rule: Any) -> Any:
    """A parameter's field: its default and range (inf allowed unless ``finite=True``)."""
    rule.setdefault("finite", False)
    return checked_field(default, **rule)


class LevelTest(Enum):
    """When the paper's test on R itself runs (docs/detector.md, D16)."""

    ALWAYS = "always"
    """From the start, with Coll_bias0 until a learned bias is set (the paper)."""
    LEARNED = "learned"
    """Once a set service has applied a learned bias; before that only the change test runs."""


class BiasGuard(Enum):
    """How the applied Coll_bias relates to the learned Coll_ident (see docs/detector.md, D6)."""

    NONE = "none"
    """Eq. 14 as written: after a new Coll_ident the bias approaches it from below over τa."""
    COMMITTED_IDENT = "committed-ident"
    """The applied bias never lies below the last committed Coll_ident (keeps S_coll > S_ident);
    during a learning, the level test's never below margin × the pending Coll_ident."""


@dataclass(frozen=True, slots=True)
class DetectorParams:
    # --- pre-processing (§3.2) -------------------------------------------------------------
    filter_cutoff_hz: float = _param(15.0, gt=0, unit="Hz")
    """-3 dB bandwidth of the identical low-pass on I and I_DM (paper: 10–20 Hz)."""
    filter_order: int = _param(2, ge=1, le=4)
    """Number of first-order sections. ≥ 2 keeps derivative noise independent of the rate."""
    residue_filtered: bool = _param(True)
    """R = LPF(I) − LPF(I_DM) (True) or the raw I − I_DM (False). Eq. 1."""
    change_cutoff_hz: float | None = _param(8.0, gt=0, unit="Hz")
    """The change test's own low-pass on I − I_DM, below the arm's vibration modes (D16); None:
    the change of R from the filter above."""
    residue_change_s: float = _param(0.075, ge=0, unit="s")
    """The change test compares the change of R over this long with its threshold (D16; 0: no
    change test, the paper)."""
    change_model_k: float = _param(0.15, ge=0)
    """The change test's model error adds this share of I_DM's own change over the window (D16):
    a model off by that much in inertia or payload changes R by that share of I_DM's change."""
    level_test: LevelTest = _param(LevelTest.ALWAYS)
    """When the test on R itself runs: always (the paper) or once a learned bias is set (D16)."""

    # --- noise bounds on dp_I − dp_IDM (§3.2.1, Fig. 8) ------------------------------------
    noise_tau_s: float = _param(2.0, gt=0, unit="s")
    """Time constant of the online estimate of the derivative-error statistics."""
    noise_k: float = _param(4.0, gt=0)
    """Th_max/Th_min = mean ± noise_k·σ."""
    impulse_k: float = _param(12.0, gt=0)
    """The much higher impulse bound = mean ± impulse_k·σ."""
    noise_clip_k: float = _param(3.0, gt=0)
    """Each update of σ sees at most noise_clip_k·σ, so a collision cannot inflate the band."""
    noise_floor_aps: float = _param(0.5, gt=0, unit="A/s")
    """Lower limit of σ (A/s): quantised or noise-free inputs must not collapse the band."""
    noise_steady_only: bool = _param(False)
    """Learn the noise statistic in STEADY only, where e is sensor noise and not model error."""

    # --- motion FSM (§3.2) -----------------------------------------------------------------
    steady_didm_aps: float = _param(4.0, ge=0, unit="A/s")
    """STEADY needs |d I_DM/dt| ≤ this (A/s). The paper gives no value."""
    steady_ddidm_aps2: float = _param(40.0, ge=0, unit="A/s²")
    """... and |d² I_DM/dt²| ≤ this (A/s²)."""
    moving_sync_ratio: float = _param(0.5, ge=0)
    """Fig. 8b: same-sign derivatives count as MOVING only if |e| ≤ ratio·|dp_IDM|; inf = paper."""

    # --- model error (§3.1) ----------------------------------------------------------------
    ts_s: float = _param(0.2, gt=0, unit="s")
    """Eq. 8: sampling time of the steady-state estimate (paper: 0.2 s)."""
    delta: float = _param(0.5, ge=0, le=1)
    """Eq. 9: weight of est_err against err_us (paper: 0.5)."""
    unsteady_buffer_s: float = _param(1.0, gt=0, unit="s")
    """Eqs. 10–11 run on the residue samples of the last this-many seconds of the unsteady state."""
    estimator_delay_s: float = _param(0.06, ge=0, unit="s")
    """The m̂err block sees R delayed by this, so a collision's fast rise stands out. 0 = paper."""
    steady_window_s: float = _param(4.0, gt=0, unit="s")
    """Eq. 7 restarts after this long in one steady interval (seeded with its own value)."""

    # --- thresholds (eqs. 3, 4, 17) ---------------------------------------------------------
    coll_bias0_a: PerJoint = _param(1.0, ge=0, unit="A", finite=True)
    """Coll_bias0 per joint (A): the sensitivity used until an adaptation is requested."""
    coll_bias_floor_a: PerJoint = _param(0.15, ge=0, unit="A", finite=True)
    """Floor of the applied Coll_bias (A): the smallest collision current meant to be detected."""
    alpha: float = _param(1.05, ge=1)
    """Eq. 17: S_coll = α·S (paper: slightly greater than one)."""


    # --- learning and adaptation (§4, eqs. 12–16) ------------------------------------------
    tau_a_s: float = _param(600.0, gt=0, unit="s")
    """Eq. 14: time constant of the slow adaptation (paper: a rise time of minutes)."""
    learning_cycles: int = _param(3, ge=1)
    """Learning lasts this many complete work cycles (paper: 3)."""
    learning_time_s: float | None = _param(None, gt=0, unit="s")
    """If set, learning lasts this long instead of a number of cycles."""
    cycle_length_s: float | None = _param(None, gt=0, unit="s")
    """If set, a cycle is this long; otherwise cycles are counted on the cycle-start marker."""
    ident_margin: float = _param(1.25, ge=1)
    """The learned Coll_bias tends to this factor times Coll_ident (eqs. 14–15, D17; 1: the
    paper): what one learning run saw, another program exceeds."""
    confirm_s: float = _param(0.5, ge=0, unit="s")
    """A new Coll_ident becomes final after this long without a trip; a trip rolls it back."""
    bias_guard: BiasGuard = _param(BiasGuard.COMMITTED_IDENT)

    # --- trips, warm-up, gaps --------------------------------------------------------------
    freeze_hold_s: float = _param(0.3, ge=0, unit="s")
    """After a trip, the estimators of that joint stop learning until this long after its last
    trip..."""
    freeze_max_s: float = _param(1.0, ge=0, unit="s")
    """... but never longer than this after the episode's first trip (no joint locks up)."""
    warmup_s: float = _param(0.5, ge=0, unit="s")
    """No collision test this long after start, a gap or a reset (Remark 2)."""
    max_gap_s: float = _param(0.1, gt=0, unit="s")
    """A sample interval longer than this resets the signal chain and starts a new warm-up."""

    # Free text for reports; not used by the algorithm.
    preset: str = field(default="default", compare=False)

    def __post_init__(self) -> None:
        _validate(self)

    def per_joint(self, n_joints: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Coll_bias0 and the bias floor as n-tuples."""
        return (
            _expand("coll_bias0_a", self.coll_bias0_a, n_joints),
            _expand("coll_bias_floor_a", self.coll_bias_floor_a, n_joints),
        )

    def with_overrides(self, **changes: Any) -> DetectorParams:
        return replace(self, **changes)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if f.name != "preset")

    def updated(self, mapping: dict[str, Any]) -> DetectorParams:
        """These parameters with the values of a plain mapping (from YAML, JSON or flags).

        Unknown keys and values of the wrong type raise :class:`ConfigError` with ``key`` set,
        so that callers can add the file and line.
        """
        known = {f.name: f for f in fields(self)}
        known_specs = _specs()
        changes: dict[str, Any] = {}
        for key, value in mapping.items():
            if key not in known or key == "preset":
                close = [k for k in known if k != "preset" and (key in k or k in key)]
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ConfigError(f"unknown detector parameter{hint}", key=key)
            changes[key] = convert(known_specs[key], value)
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """A plain, JSON-serialisable view (used for the config hash and reports)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Enum):
                value = value.value
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out


def _expand(name: str, value: PerJoint, n_joints: int) -> tuple[float, ...]:
    if isinstance(value, tuple):
        if len(value) != n_joints:
            raise ConfigError(
                f"expected one value per joint ({n_joints}), got {len(value)}", key=name
            )
        return value
    return (float(value),) * n_joints


def _specs() -> dict[str, Spec]:
    return {s.name: s for s in specs(DetectorParams) if s.name != "preset"}


def _validate(p: DetectorParams) -> None:
    for spec in _specs().values():  # each field's type and range, declared with the field
        check(spec, getattr(p, spec.name))
    # the rules that involve more than one field, or say more than a range
    if p.impulse_k <= p.noise_k:
        raise ConfigError(
            f"expected impulse_k > noise_k ({p.noise_k}), got {p.impulse_k!r}", key="impulse_k"
        )
    if p.residue_change_s == 0.0 and p.level_test is not LevelTest.ALWAYS:
        raise ConfigError(
            "without a change test (residue_change_s: 0) the level test must run always: "
            "nothing would be tested before a learning",
            key="level_test",
        )
    if p.filter_cutoff_hz > 200.0:
        raise ConfigError(
            f"expected a bandwidth ≤ 200 Hz (paper: 10–20 Hz), got {p.filter_cutoff_hz!r}",
            key="filter_cutoff_hz",
        )


DEFAULT = DetectorParams()

# The paper read literally: R tested alone from the start, the learned bias applied as learned,
# no estimator delay, eq. 7 never restarted, Fig. 8b's same-sign rule, no bias floor, no
# confirmation window, no freeze after a trip, eq. 14 unguarded.
PAPER_LITERAL = DetectorParams(
    residue_change_s=0.0,
    ident_margin=1.0,
    moving_sync_ratio=math.inf,
    estimator_delay_s=0.0,
    steady_window_s=math.inf,
    coll_bias_floor_a=0.0,
    confirm_s=0.0,
    freeze_hold_s=0.0,
    freeze_max_s=0.0,
    bias_guard=BiasGuard.NONE,
    preset="paper-literal",
)

# The paper's test on R alone with this project's other decisions (D1–D15): the default before the
# change test and the learning margin (D16–D17), kept so that benchmarks show what they buy.
LEVEL_ONLY = DetectorParams(
    residue_change_s=0.0,
    ident_margin=1.0,
    preset="level-only",
)

PRESETS: dict[str, DetectorParams] = {
    "default": DEFAULT,
    "level-only": LEVEL_ONLY,
    "paper-literal": PAPER_LITERAL,
}


def preset(name: str) -> DetectorParams:
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}") from None
