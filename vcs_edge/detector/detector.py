"""The n-joint virtual collision sensor: ``step(sample) -> Decision`` and a batch run.

One sample per control cycle goes through, per joint (Fig. 12b):

1. the identical low-pass on I and I_DM and their derivatives (:mod:`.filters`), and the
   residue R = I − I_DM (eq. 1) through its own low-pass (D16);
2. the motion FSM with its noise bounds (:mod:`.motion`);
3. two tests, each a :class:`~.channel.Channel` (m̂err from its statistic delayed by
   ``estimator_delay_s``, eqs. 7–11; the bias-estimation block, eqs. 12–16; S = m̂err + Coll_bias
   and S_coll = α·S, eqs. 4 and 17): the level test on |R| (the paper's, eq. 3), which runs once
   a learned bias is set (``level_test``), and the change test on the change of R over
   ``residue_change_s`` (D16); either trips the joint; neither runs in MOVING (§3.2).

After a trip, the joint's estimators stop learning (the collision is not model error) for at
most ``freeze_max_s`` (docs/detector.md, D7). Time comes from the samples only; the detector has
no clock, no I/O and no logging. :meth:`Detector.run_batch` runs the same kernel over recorded
arrays, so the two paths give bitwise-identical results.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Final

from vcs_edge.detector.channel import Channel
from vcs_edge.detector.filters import CascadeLowPass, section_gain, section_omega
from vcs_edge.detector.motion import IMPULSE, MOVING, STEADY, MotionMonitor, MotionState
from vcs_edge.detector.params import DEFAULT, BiasGuard, DetectorParams, LevelTest
from vcs_edge.detector.ring import Ring3
from vcs_edge.detector.sensitivity import (
    SensitivityState,
    Service,
    advance,
)
from vcs_edge.detector.values import (
    BatchResult,
    Decision,
    DetectorCounters,
    DetectorState,
    Sample,
)

if TYPE_CHECKING:
    import numpy.typing as npt

MAX_JOINTS: Final = 12
MAX_ABS_CURRENT_A: Final = 1.0e4
"""A larger |current| is not a drive's: the sample is rejected (it would overflow the filters)."""

_INIT: Final = SensitivityState.INIT
_LEARNING: Final = SensitivityState.LEARNING


def _ratio(x: float, threshold: float) -> float:
    """|statistic|/threshold; a zero threshold (a zero floor) makes any residue infinite."""
    if threshold > 0.0:
        return x / threshold
    return math.inf if x > 0.0 else 0.0


class _Joint:
    """Per-joint blocks and the trip bookkeeping of the freeze rule."""

    __slots__ = (
        "change",
        "filt_i",
        "filt_m",
        "filt_r",
        "freeze_end",
        "freeze_first",
        "freeze_last",
        "freeze_start",
        "frozen",
        "history",
        "level",
        "monitor",
        "relearning",
    )

    def __init__(self, p: DetectorParams, coll_bias0: float) -> None:
        self.filt_i = CascadeLowPass(p.filter_cutoff_hz, p.filter_order)
        self.filt_m = CascadeLowPass(p.filter_cutoff_hz, p.filter_order)
        # The change test's own low-pass on I − I_DM (D16); None: it tests the change of R.
        self.filt_r = (
            None
            if p.change_cutoff_hz is None or p.residue_change_s == 0.0
            else CascadeLowPass(p.change_cutoff_hz, p.filter_order)
        )
        self.monitor = MotionMonitor(p.noise_k, p.impulse_k, p.noise_clip_k, p.noise_floor_aps)
        self.level = Channel(p, coll_bias0)
        self.change = Channel(p, coll_bias0) if p.residue_change_s > 0.0 else None
        # (t, R, I_DM) of the tested samples of the last residue_change_s (D16)
        self.history = Ring3()
        self.reset_chain()

    @property
    def channels(self) -> tuple[Channel, ...]:
        return (self.level,) if self.change is None else (self.level, self.change)

    def reset_chain(self) -> None:
        """Forget the signal history (start, gap, restart); the learned bias is kept."""
        self.monitor.reset()
        for channel in self.channels:
            channel.reset_chain()
        self.history.clear()
        self.frozen = False
        self.relearning = False
        self.freeze_first = -math.inf
        self.freeze_last = -math.inf
        # Delayed samples with freeze_start <= t < freeze_end are not learned.
        self.freeze_start = math.inf
        self.freeze_end = math.inf


class Detector:
    """The virtual collision sensor for ``n_joints`` joints (1–12)."""

    def __init__(self, n_joints: int, params: DetectorParams = DEFAULT) -> None:
        if not isinstance(n_joints, int):
            # the compiled build (vcs_edge/_build.py) checks the annotation and raises this too
            raise TypeError(f"n_joints must be an integer, got {n_joints!r}")
        if not 1 <= n_joints <= MAX_JOINTS:
            raise ValueError(f"n_joints must be an integer in 1..{MAX_JOINTS}, got {n_joints!r}")
        self.n_joints = n_joints
        self.params = params
        bias0, floor = params.per_joint(n_joints)
        self._floor = floor
        self._joints = [_Joint(params, b) for b in bias0]
        self._omega = section_omega(params.filter_cutoff_hz, params.filter_order)
        self._omega_r = (
            self._omega
            if params.change_cutoff_hz is None
            else section_omega(params.change_cutoff_hz, params.filter_order)
        )
        self._gain_r = 0.0
        self._guard = params.bias_guard is BiasGuard.COMMITTED_IDENT
        self._level_always = params.level_test is LevelTest.ALWAYS
        # The parameters the kernel reads per sample, as plain attributes (in the compiled build,
        # native fields of this object rather than attribute lookups on a dataclass).
        self._max_gap_s = params.max_gap_s
        self._warmup_s = params.warmup_s
        self._noise_tau_s = params.noise_tau_s
        self._steady_didm = params.steady_didm_aps
        self._steady_ddidm = params.steady_ddidm_aps2
        self._sync_ratio = params.moving_sync_ratio
        self._alpha = params.alpha
        self._delay = params.estimator_delay_s
        self._filtered = params.residue_filtered
        self._steady_only = params.noise_steady_only
        self._freeze_hold = params.freeze_hold_s
        self._freeze_max = params.freeze_max_s
        self._change_s = params.residue_change_s
        self._change_k = params.change_model_k
        self._last_dt = -1.0
        self._gain = 0.0
        self._noise_w = 0.0
        self._inv_dt = 0.0
        self._t_last: float | None = None
        self._warm_until = 0.0
        # sensitivity FSM
        self.sensitivity = SensitivityState.IDLE
        self.bias_generation = 0
        self._learn_t0 = 0.0
        self._learn_markers = 0
        self._pre_learning: DetectorState | None = None
        # counters
        self._samples = 0
        self._rejected = 0
        self._gaps = 0
        self._ignored_requests = 0
        self._last: Decision | None = None

    # --- public API ------------------------------------------------------------------------
    def step(self, sample: Sample) -> Decision:
        return self._step(
            sample.t, sample.measured, sample.feedforward, sample.adapt_request, sample.cycle_start
        )

    def step_values(
        self,
        t: float,
        measured: Sequence[float],
        feedforward: Sequence[float],
        adapt_request: bool = False,
        cycle_start: bool = False,
    ) -> Decision:
        """:meth:`step` without building a :class:`Sample` (the replay and daemon hot path)."""
        return self._step(t, measured, feedforward, adapt_request, cycle_start)

    def restart(self) -> None:
        """Restart the signal chain at the next sample (e.g. on arming); keeps what is learned."""
        self._t_last = None

    @property
    def counters(self) -> DetectorCounters:
        return DetectorCounters(
            self._samples, self._rejected, self._gaps, self._ignored_requests
        )

    def export_state(self) -> DetectorState:
        """The learned sensitivity. During a learning, the one applied before it started."""
        if self.sensitivity is _INIT or self.sensitivity is _LEARNING:
            assert self._pre_learning is not None
            return self._pre_learning
        return self._snapshot()

    def _snapshot(self) -> DetectorState:
        return DetectorState(
            joints=tuple(j.level.bias.snapshot() for j in self._joints),
            bias_generation=self.bias_generation,
            learning_interrupted=False,
            change=tuple(j.change.bias.snapshot() for j in self._joints if j.change is not None),
        )

    def restore_state(self, state: DetectorState) -> None:
        if len(state.joints) != self.n_joints:
            raise ValueError(
                f"state has {len(state.joints)} joints, detector has {self.n_joints}"
            )
        if state.change and len(state.change) != self.n_joints:
            raise ValueError(
                f"state has {len(state.change)} change-test joints, detector has {self.n_joints}"
            )
        for j, joint in enumerate(self._joints):
            joint.level.bias.restore(state.joints[j])
            # A state without the change test's part (an older file) leaves it at Coll_bias0.
            if joint.change is not None and state.change:
                joint.change.bias.restore(state.change[j])
        self.bias_generation = state.bias_generation
        self.sensitivity = SensitivityState.IDLE

    def run_batch(
        self,
        t: npt.ArrayLike,
        measured: npt.ArrayLike,
        feedforward: npt.ArrayLike,
        adapt_request: npt.ArrayLike | None = None,
        cycle_start: npt.ArrayLike | None = None,
    ) -> BatchResult:
        """Run recorded arrays (t: (N,), measured/feedforward: (N, n)) through the same kernel."""
        import numpy as np

        t_arr = np.asarray(t, dtype=float)
        i_arr = np.asarray(measured, dtype=float)
        m_arr = np.asarray(feedforward, dtype=float)
        n = len(t_arr)
        if i_arr.shape != (n, self.n_joints) or m_arr.shape != (n, self.n_joints):
            raise ValueError(
                f"expected measured and feedforward of shape ({n}, {self.n_joints}), "
                f"got {i_arr.shape} and {m_arr.shape}"
            )
        req = (
            np.zeros(n, dtype=bool) if adapt_request is None else np.asarray(adapt_request, bool)
        )
        cyc = np.zeros(n, dtype=bool) if cycle_start is None else np.asarray(cycle_start, bool)
        decisions = [
            self._step(tt, ii, mm, rr, cc)
            for tt, ii, mm, rr, cc in zip(
                t_arr.tolist(), i_arr.tolist(), m_arr.tolist(), req.tolist(), cyc.tolist(),
                strict=True,
            )
        ]
        return BatchResult.from_decisions(decisions, self.n_joints)

    # --- the kernel ------------------------------------------------------------------------
    def _reject(self, t: float) -> Decision:
        self._rejected += 1
        n = self.n_joints
        last = self._last
        nan = (math.nan,) * n
        return Decision(
            t=t,
            collision=(False,) * n,
            residue=nan,
            s_coll=last.s_coll if last else nan,
            s_ident=last.s_ident if last else nan,
            m_err=last.m_err if last else nan,
            coll_bias=last.coll_bias if last else nan,
            motion=last.motion if last else (MotionState.STEADY,) * n,
            sensitivity=self.sensitivity,
            bias_generation=self.bias_generation,
            warming_up=last.warming_up if last else True,
            rejected=True,
            change=(math.nan,) * n if self.params.residue_change_s > 0.0 else (),
            s_change=last.s_change if last else (),
            change_bias=last.change_bias if last else (),
            ratio=(0.0,) * n,
        )

    def _step(
        self,
        t: float,
        measured_in: Sequence[float],
        feedforward_in: Sequence[float],
        adapt_request: bool,
        cycle_start: bool,
    ) -> Decision:
        n = self.n_joints
        # Lists: the compiled build indexes them natively.
        measured: list[float] = (
            measured_in if isinstance(measured_in, list) else list(measured_in)
        )
        feedforward: list[float] = (
            feedforward_in if isinstance(feedforward_in, list) else list(feedforward_in)
        )
        # Bad input never enters the state.
        if len(measured) != n or len(feedforward) != n or not -math.inf < t < math.inf:
            return self._reject(t)
        # NaN fails both comparisons; inf and absurd values fail the bound.
        for j in range(n):
            v = measured[j]
            if not -MAX_ABS_CURRENT_A <= v <= MAX_ABS_CURRENT_A:
                return self._reject(t)
            v = feedforward[j]
            if not -MAX_ABS_CURRENT_A <= v <= MAX_ABS_CURRENT_A:
                return self._reject(t)
        t_last = self._t_last
        if t_last is not None and t <= t_last:
            return self._reject(t)
        self._samples += 1
        joints = self._joints

        # Start, gap (a documented rule: restart the chain, keep the learning) or normal step.
        start = t_last is None
        if t_last is not None and t - t_last > self._max_gap_s:
            self._gaps += 1
            start = True
        if start or t_last is None:
            for j in range(n):
                joint = joints[j]
                joint.reset_chain()
                joint.filt_i.reset(measured[j])
                joint.filt_m.reset(feedforward[j])
                if joint.filt_r is not None:
                    joint.filt_r.reset(measured[j] - feedforward[j])
            self._warm_until = t + self._warmup_s
            dt = 0.0
            inv_dt = 0.0
        else:
            dt = t - t_last
            if dt != self._last_dt:
                self._last_dt = dt
                self._gain = section_gain(self._omega, dt)
                self._gain_r = section_gain(self._omega_r, dt)
                self._noise_w = 1.0 - math.exp(-dt / self._noise_tau_s)
                self._inv_dt = 1.0 / dt
            inv_dt = self._inv_dt
        self._t_last = t
        warming = t < self._warm_until

        self._advance_sensitivity(t, adapt_request, cycle_start)

        gain = self._gain
        gain_r = self._gain_r
        noise_w = self._noise_w
        steady_didm = self._steady_didm
        steady_ddidm = self._steady_ddidm
        sync_ratio = self._sync_ratio
        alpha = self._alpha
        delay = self._delay
        filtered = self._filtered
        guard = self._guard
        steady_only = self._steady_only

        floor = self._floor
        freeze_hold = self._freeze_hold
        freeze_max = self._freeze_max
        horizon = t - delay
        change_horizon = t - self._change_s
        change_k = self._change_k
        learn_bias = not warming
        residues: list[float] = []
        motions: list[MotionState] = []
        collision: list[bool] = []
        s_colls: list[float] = []
        s_idents: list[float] = []
        m_errs: list[float] = []
        biases: list[float] = []
        ratios: list[float] = []
        changes: list[float] = []
        s_changes: list[float] = []
        change_biases: list[float] = []
        level_always = self._level_always
        learning = self.sensitivity is _INIT or self.sensitivity is _LEARNING
        for j in range(n):
            joint = joints[j]
            # 1. pre-processing and residue
            fi = joint.filt_i
            fm = joint.filt_m
            fr = joint.filt_r
            if start:
                i_f = fi.output
                m_f = fm.output
                r_c = fr.output if fr is not None else 0.0
            else:
                i_f = fi.update(measured[j], gain)
                m_f = fm.update(feedforward[j], gain)
                # the change test's residue on its own low-pass (D16); LPF(I) − LPF(I_DM) =
                # LPF(I − I_DM), the filter being linear
                r_c = fr.update(measured[j] - feedforward[j], gain_r) if fr is not None else 0.0
            r = i_f - m_f if filtered else measured[j] - feedforward[j]  # eq. 1
            if fr is None:
                r_c = r
            # 2. motion FSM and its noise bounds
            d_i = fi.derivative(inv_dt)
            d_m = fm.derivative(inv_dt)
            state = joint.monitor.update(
                d_i, d_m, fm.second_derivative(inv_dt), steady_didm, steady_ddidm, sync_ratio
            )
            abs_r = r if r >= 0.0 else -r
            change = joint.change
            if change is not None:
                # D16: the change of R since the last tested sample at least change_s ago
                hist = joint.history
                while hist.size > 1 and hist.at(1).a <= change_horizon:
                    hist.pop()
                if hist.size:
                    ref = hist.at(0)
                    dr = r_c - ref.b
                    dm = m_f - ref.c
                else:
                    dr = dm = 0.0
                if state is not MOVING or not hist.size:
                    hist.push(t, r_c, m_f)
                abs_dr = dr if dr >= 0.0 else -dr
            frozen = joint.frozen
            if not (frozen or start) and (
                state is STEADY or (not steady_only and state is not IMPULSE)
            ):
                joint.monitor.learn(d_i - d_m, noise_w, clip=not warming)
            # 3. m̂err from the residue delayed by estimator_delay_s (D1), the bias-estimation
            # block (eqs. 12–16; its parallel test is "defined as in (3)", so it too skips
            # MOVING) and the thresholds (eqs. 4 and 17)
            freeze_start = joint.freeze_start
            freeze_end = joint.freeze_end
            steady = state is STEADY
            learn = learn_bias and not frozen and state is not MOVING
            tested = not warming and state is not MOVING  # §3.2: no test in MOVING
            level = joint.level
            m_err = level.m_err(t, abs_r, steady, horizon, freeze_start, freeze_end)
            s_ident = level.bias.update(t, dt, abs_r, m_err, learn)
            b = level.applied_bias(floor[j], guard)
            if guard and learning:
                # D6 during a learning: the level test stays above what the bias block is
                # learning (S_coll > S_ident, §5), so the learning run does not stop itself
                pending = level.bias.margin * level.bias.pending
                if pending > b:
                    b = pending
            s_coll = alpha * (m_err + b)  # eqs. 4 and 17
            # 4. the collision tests (eq. 3): the level test (with level_test: learned only once
            # a learned bias is set, D16) and the change test
            level_on = tested and (level_always or level.bias.learned)
            trip = level_on and abs_r > s_coll
            ratio = _ratio(abs_r, s_coll) if level_on else 0.0
            if change is not None:
                # the change of the model's own current, a share of which is model error (D16)
                m_err_c = change.m_err(
                    t, abs_dr, steady, horizon, freeze_start, freeze_end
                ) + change_k * (
                    dm if dm >= 0.0 else -dm
                )
                change.bias.update(t, dt, abs_dr, m_err_c, learn)
                b_c = change.applied_bias(floor[j], guard)
                s_change = alpha * (m_err_c + b_c)
                if tested:
                    trip = trip or abs_dr > s_change
                    ratio_c = _ratio(abs_dr, s_change)
                    if ratio_c > ratio:
                        ratio = ratio_c
                changes.append(dr)
                s_changes.append(s_change)
                change_biases.append(b_c)
            residues.append(r)
            motions.append(state)
            collision.append(trip)
            ratios.append(ratio)
            s_colls.append(s_coll)
            s_idents.append(s_ident)
            m_errs.append(m_err)
            biases.append(b)
        # 5. the freeze rule (D7)
        for j in range(n):
            joint = joints[j]
            if collision[j]:
                self._on_trip(joint, t, delay)
            elif joint.frozen and (
                t - joint.freeze_last >= freeze_hold or t - joint.freeze_first >= freeze_max
            ):
                joint.frozen = False
                joint.freeze_end = t
            elif joint.relearning and t - joint.freeze_last >= freeze_hold:
                joint.relearning = False

        # tuple.__new__ rather than Decision(...): a named tuple's own __new__ is a Python
        # function, an interpreted frame per sample in the compiled build.
        decision: Decision = tuple.__new__(Decision, (
            t,
            tuple(collision),
            tuple(residues),
            tuple(s_colls),
            tuple(s_idents),
            tuple(m_errs),
            tuple(biases),
            tuple(motions),
            self.sensitivity,
            self.bias_generation,
            warming,
            False,
            tuple(changes),
            tuple(s_changes),
            tuple(change_biases),
            tuple(ratios),
        ))
        self._last = decision
        return decision

    def _on_trip(self, joint: _Joint, t: float, delay: float) -> None:
        """D7: a trip freezes the joint's learning, bounded by freeze_max_s per episode."""
        joint.freeze_last = t
        for channel in joint.channels:
            channel.bias.rollback()  # the collision's ramp is not learned as Coll_ident
        p = self.params
        if joint.frozen or joint.relearning or p.freeze_max_s <= 0.0:
            if joint.frozen and t - joint.freeze_first >= p.freeze_max_s:
                # Cap reached while still tripping: learn again until the trips stop.
                joint.frozen = False
                joint.freeze_end = t
                joint.relearning = True
            return
        joint.frozen = True
        joint.freeze_first = t
        # Everything not yet learned, back to the delay, belongs to this episode.
        joint.freeze_start = t - delay
        joint.freeze_end = math.inf

    def _advance_sensitivity(self, t: float, adapt_request: bool, cycle_start: bool) -> None:
        p = self.params
        state = self.sensitivity
        done = False
        if state is SensitivityState.INIT and cycle_start:
            self._learn_markers += 1
        if state is SensitivityState.LEARNING:
            if cycle_start:
                self._learn_markers += 1
            if p.learning_time_s is not None:
                done = t - self._learn_t0 >= p.learning_time_s
            elif p.cycle_length_s is not None:
                done = t - self._learn_t0 >= p.learning_cycles * p.cycle_length_s
            else:
                # The first marker begins the first complete cycle.
                done = self._learn_markers >= p.learning_cycles + 1
        if adapt_request and state in (SensitivityState.INIT, SensitivityState.LEARNING):
            self._ignored_requests += 1
        new_state, services = advance(state, adapt_request, done)
        for service in services:
            if service is Service.INIT:
                self._pre_learning = replace(self._snapshot(), learning_interrupted=True)
                self._learn_t0 = t
                self._learn_markers = 1 if cycle_start else 0
                for joint in self._joints:
                    for channel in joint.channels:
                        channel.bias.service_init()
            elif service is Service.SET:
                for joint in self._joints:
                    for channel in joint.channels:
                        channel.bias.service_set()
                self.bias_generation += 1
                self._pre_learning = None
            else:
                for joint in self._joints:
                    for channel in joint.channels:
                        channel.bias.service_adapt()
        self.sensitivity = new_state
