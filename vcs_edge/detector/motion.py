"""The five-state motion FSM of each joint (§3.2, Fig. 6) and its noise bounds (§3.2.1, Fig. 8).

All transition rules live in :func:`classify`. The state follows from the present derivatives and
the noise bounds, plus one memory bit, which current changed its trend last, so that REVERSING can
be told from REVERSING_DM. So every state can follow every other, and the tests cover all 25 pairs.

Only two properties of the state change what the detector does:

* STEADY or not picks the model-error estimator (eqs. 7–8 or eqs. 9–11);
* MOVING skips the collision test (§3.2: the only state that is surely safe).

REVERSING, REVERSING_DM and IMPULSE are all tested, and all use the unsteady estimator; they are
told apart for diagnosis and plots.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Final

# σ of a Gaussian is 1.2533 × its mean absolute deviation.
_MAD_TO_SIGMA: Final = math.sqrt(math.pi / 2.0)


class MotionState(Enum):
    STEADY = 0
    MOVING = 1
    REVERSING = 2
    """Only the measured current I changes its trend (its derivative's sign flipped)."""
    REVERSING_DM = 3
    """Only the model current I_DM changes its trend."""
    IMPULSE = 4
    """The derivative error beats the much higher impulse bound (Fig. 8c)."""

    @property
    def tested(self) -> bool:
        """§3.2: the collision test is skipped in MOVING only."""
        return self is not MotionState.MOVING


STATES = tuple(MotionState)
# Enum members looked up on the class cost a descriptor call each; the hot path uses these
# (Final: the compiled build reads them from C statics, not the module's dict).
STEADY: Final = MotionState.STEADY
MOVING: Final = MotionState.MOVING
REVERSING: Final = MotionState.REVERSING
REVERSING_DM: Final = MotionState.REVERSING_DM
IMPULSE: Final = MotionState.IMPULSE
_INF: Final = math.inf


def classify(
    d_i: float,
    d_idm: float,
    dd_idm: float,
    band_lo: float,
    band_hi: float,
    impulse_lo: float,
    impulse_hi: float,
    steady_didm: float,
    steady_ddidm: float,
    sync_ratio: float,
    i_flipped_last: bool,
) -> MotionState:
    """The motion state of one joint from its derivatives (A/s, A/s²) and bounds.

    ``band_lo``/``band_hi`` are Th_min/Th_max on e = dp_I − dp_IDM; ``impulse_*`` the impulse
    bounds; ``i_flipped_last`` tells whether I's derivative changed sign more recently than
    I_DM's. Rules, in priority order:

    1. STEADY: I_DM almost constant, |dp_IDM| and |d²I_DM| both small (§3.2, first bullet). It is
       recognised on I_DM alone, and the test stays active in it.
    2. MOVING: e within [Th_min, Th_max] (Fig. 8a).
    3. MOVING: both derivatives beyond the bounds with the same sign and, with a finite
       ``sync_ratio``, synchronous: |e| ≤ sync_ratio·|dp_IDM| (our deviation, D3). A synchronous
       motion outranks the impulse bound, which is a noise bound: at an acceleration onset a
       10 % inertia error alone puts e far beyond it.
    4. IMPULSE: e outside the impulse bounds (Fig. 8c).
    5. MOVING: with ``sync_ratio`` = inf, the literal Fig. 8b rule: same sign is enough. It then
       ranks below IMPULSE, as in the paper.
    6. Otherwise the currents disagree: REVERSING if I changed its trend last, else
       REVERSING_DM (Fig. 8d).
    """
    if -steady_didm <= d_idm <= steady_didm and -steady_ddidm <= dd_idm <= steady_ddidm:
        return STEADY
    e = d_i - d_idm
    if band_lo <= e <= band_hi:
        return MOVING
    half = 0.5 * (band_hi - band_lo)
    same_sign = (d_i > half and d_idm > half) or (d_i < -half and d_idm < -half)
    literal = sync_ratio == _INF
    if same_sign and not literal and abs(e) <= sync_ratio * abs(d_idm):
        return MOVING
    if e > impulse_hi or e < impulse_lo:
        return IMPULSE
    if same_sign and literal:
        return MOVING
    return REVERSING if i_flipped_last else REVERSING_DM


class MotionMonitor:
    """Noise bounds and trend memory of one joint; :meth:`update` returns the motion state.

    The noise statistic is an exponentially weighted mean and mean absolute deviation of
    e = dp_I − dp_IDM, with time constant ``noise_tau_s``. Each update is winsorised at
    ``clip_k``·σ, so that a collision (or any burst) can widen the band only slowly, and the band
    never falls below ``floor`` A/s (docs/detector.md, D2).
    """

    __slots__ = (
        "clip_k",
        "floor",
        "i_flipped_last",
        "impulse_k",
        "mad",
        "mean",
        "noise_k",
        "sign_i",
        "sign_idm",
        "state",
    )

    def __init__(self, noise_k: float, impulse_k: float, clip_k: float, floor: float) -> None:
        self.noise_k = noise_k
        self.impulse_k = impulse_k
        self.clip_k = clip_k
        self.floor = floor
        self.reset()

    def reset(self) -> None:
        self.mean = 0.0
        self.mad = self.floor / _MAD_TO_SIGMA
        self.sign_i = 0
        self.sign_idm = 0
        self.i_flipped_last = False
        self.state = STEADY

    @property
    def sigma(self) -> float:
        s = self.mad * _MAD_TO_SIGMA
        return s if s > self.floor else self.floor

    def bounds(self) -> tuple[float, float, float, float]:
        """(Th_min, Th_max, impulse_lo, impulse_hi) in A/s."""
        s = self.sigma
        m = self.mean
        return (m - self.noise_k * s, m + self.noise_k * s, m - self.impulse_k * s,
                m + self.impulse_k * s)

    def learn(self, e: float, weight: float, clip: bool) -> None:
        """One update of the noise statistic with the EWMA weight of this sample."""
        dev = e - self.mean
        if clip:
            limit = self.clip_k * self.sigma
            if dev > limit:
                dev = limit
            elif dev < -limit:
                dev = -limit
        self.mean += weight * dev
        self.mad += weight * (abs(dev) - self.mad)

    def update(
        self,
        d_i: float,
        d_idm: float,
        dd_idm: float,
        steady_didm: float,
        steady_ddidm: float,
        sync_ratio: float,
    ) -> MotionState:
        sigma = self.mad * _MAD_TO_SIGMA
        if sigma < self.floor:
            sigma = self.floor
        m = self.mean
        half = self.noise_k * sigma
        lo = m - half
        hi = m + half
        wide = self.impulse_k * sigma
        # Trend memory: a sign counts once the derivative is clear of its noise level.
        sign_i = 1 if d_i > half else (-1 if d_i < -half else 0)
        if sign_i and sign_i != self.sign_i:
            self.sign_i = sign_i
            self.i_flipped_last = True
        sign_idm = 1 if d_idm > steady_didm else (-1 if d_idm < -steady_didm else 0)
        if sign_idm and sign_idm != self.sign_idm:
            self.sign_idm = sign_idm
            self.i_flipped_last = False
        state = classify(
            d_i, d_idm, dd_idm, lo, hi, m - wide, m + wide, steady_didm, steady_ddidm,
            sync_ratio, self.i_flipped_last,
        )
        self.state = state
        return state
