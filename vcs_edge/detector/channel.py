"""One tested statistic of one joint: the paper's threshold machinery around a residue.

A channel takes ``|x|``, a residue-like statistic, and gives its threshold S_coll: the m̂err block
on ``|x|`` delayed by ``estimator_delay_s`` (eqs. 7–11, D1), the bias-estimation block
(eqs. 12–16) and S_coll = α·(m̂err + Coll_bias) (eqs. 4, 17) with the floor (D8) and the guard
(D6). Each joint has two (docs/detector.md, D16): the *level* channel on R itself, the paper's
test, and the *change* channel on the change of R over ``residue_change_s``.
"""

from __future__ import annotations

from vcs_edge.detector.model_error import ModelErrorEstimator
from vcs_edge.detector.params import DetectorParams
from vcs_edge.detector.ring import Ring3
from vcs_edge.detector.sensitivity import BiasEstimator


class Channel:
    __slots__ = ("bias", "delay", "estimator")

    def __init__(self, p: DetectorParams, coll_bias0: float) -> None:
        self.estimator = ModelErrorEstimator(
            p.ts_s, p.delta, p.steady_window_s, p.unsteady_buffer_s
        )
        self.bias = BiasEstimator(coll_bias0, p.tau_a_s, p.confirm_s, p.ident_margin)
        # (t, |x|, 1.0 if steady else 0.0) not yet seen by the m̂err block (D1)
        self.delay = Ring3()

    def reset_chain(self) -> None:
        """Forget the signal history; the learned bias is kept."""
        self.estimator.reset()
        self.delay.clear()

    def m_err(
        self,
        t: float,
        abs_x: float,
        steady: bool,
        horizon: float,
        freeze_start: float,
        freeze_end: float,
    ) -> float:
        """Feed ``|x|`` to the delay line and return m̂err of the delayed samples (eqs. 7–11).

        Delayed samples with ``freeze_start <= t < freeze_end`` are not learned (D7).
        """
        dq = self.delay
        dq.push(t, abs_x, 1.0 if steady else 0.0)
        estimator = self.estimator
        while dq.size:
            oldest = dq.at(0)
            ts = oldest.a
            if ts > horizon:
                break
            if ts < freeze_start or ts >= freeze_end:
                estimator.ingest(ts, oldest.b, oldest.c != 0.0)
            dq.pop()
        return estimator.estimate

    def applied_bias(self, floor: float, guard: bool) -> float:
        """Coll_bias as applied: eq. 14, the guard (D6) and the floor (D8)."""
        bias = self.bias
        b = bias.coll_bias
        if guard and bias.learned and bias.committed > b:
            b = bias.committed  # D6: S_coll never below the committed S_ident
        return b if b > floor else floor
