"""The n-joint virtual collision sensor: ``step(sample) -> Decision`` and a batch run.

One sample per control cycle goes through, per joint (Fig. 12b):

1. the identical low-pass on I and I_DM and their derivatives (:mod:`.filters`);
2. the residue R = I − I_DM (eq. 1);
3. the motion FSM with its noise bounds (:mod:`.motion`);
4. m̂err from the residue delayed by ``estimator_delay_s`` (:mod:`.model_error`, eqs. 7–11);
5. the bias-estimation block: S_ident (eqs. 12–13), Coll_bias (eqs. 14–16; :mod:`.sensitivity`);
6. S = m̂err + Coll_bias (eq. 4), S_coll = α·S (eq. 17), and the test |R| > S_coll (eq. 3),
   skipped in MOVING.

After a trip, the joint's estimators stop learning (the collision is not model error) for at
most ``freeze_max_s`` (docs/detector.md, D7). Time comes from the samples only; the detector has
no clock, no I/O and no logging. :meth:`Detector.run_batch` runs the same kernel over recorded
arrays, so the two paths give bitwise-identical results.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

from vcs_edge.detector.filters import CascadeLowPass, section_gain, section_omega
from vcs_edge.detector.model_error import ModelErrorEstimator
from vcs_edge.detector.motion import IMPULSE, MOVING, STEADY, MotionMonitor, MotionState
from vcs_edge.detector.params import DEFAULT, BiasGuard, DetectorParams
from vcs_edge.detector.sensitivity import (
    BiasEstimator,
    JointSensitivity,
    SensitivityState,
    Service,
    advance,
)

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

MAX_JOINTS = 12
MAX_ABS_CURRENT_A = 1.0e4
"""A larger |current| is not a drive's: the sample is rejected (it would overflow the filters)."""


@dataclass(frozen=True, slots=True)
class Sample:
    """One control cycle: time (s), measured currents I and model currents I_DM (A)."""

    t: float
    measured: Sequence[float]
    model: Sequence[float]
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
    bias_generation: int
    learning_interrupted: bool = False
    """Saved while a learning ran; restoring it resumes the bias applied before that learning."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "bias_generation": self.bias_generation,
            "learning_interrupted": self.learning_interrupted,
            "joints": [
                {
                    "coll_bias": j.coll_bias,
                    "coll0": j.coll0,
                    "target": j.target,
                    "coll_ident": j.coll_ident,
                    "t_adapt": j.t_adapt,
                    "adapting": j.adapting,
                    "learned": j.learned,
                }
                for j in self.joints
            ],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DetectorState:
        """Inverse of :meth:`as_dict`; raises KeyError/TypeError/ValueError on a bad value."""
        joints = []
        for j in data["joints"]:
            values = {k: float(j[k]) for k in ("coll_bias", "coll0", "target", "coll_ident",
                                                "t_adapt")}
            for name, v in values.items():
                if not math.isfinite(v) or v < 0:
                    raise ValueError(f"{name} = {v!r} is not a finite value ≥ 0")
            joints.append(
                JointSensitivity(
                    adapting=bool(j["adapting"]), learned=bool(j["learned"]), **values
                )
            )
        generation = int(data["bias_generation"])
        if generation < 0:
            raise ValueError(f"bias_generation = {generation} is negative")
        return cls(
            joints=tuple(joints),
            bias_generation=generation,
            learning_interrupted=bool(data.get("learning_interrupted", False)),
        )


@dataclass(frozen=True, slots=True)
class DetectorCounters:
    samples: int
    rejected: int
    gaps: int
    ignored_requests: int


class _Joint:
    """Per-joint blocks and the trip bookkeeping of the freeze rule."""

    __slots__ = (
        "bias",
        "delay",
        "estimator",
        "filt_i",
        "filt_m",
        "freeze_end",
        "freeze_first",
        "freeze_last",
        "freeze_start",
        "frozen",
        "monitor",
        "relearning",
    )

    def __init__(self, p: DetectorParams, coll_bias0: float) -> None:
        self.filt_i = CascadeLowPass(p.filter_cutoff_hz, p.filter_order)
        self.filt_m = CascadeLowPass(p.filter_cutoff_hz, p.filter_order)
        self.monitor = MotionMonitor(p.noise_k, p.impulse_k, p.noise_clip_k, p.noise_floor_aps)
        self.estimator = ModelErrorEstimator(
            p.ts_s, p.delta, p.steady_window_s, p.unsteady_buffer_s
        )
        self.bias = BiasEstimator(coll_bias0, p.tau_a_s, p.confirm_s)
        self.reset_chain()

    def reset_chain(self) -> None:
        """Forget the signal history (start, gap, restart); the learned bias is kept."""
        self.monitor.reset()
        self.estimator.reset()
        # (t, |R|, steady) not yet seen by the m̂err block (D1)
        self.delay: deque[tuple[float, float, bool]] = deque()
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
        if not isinstance(n_joints, int) or not 1 <= n_joints <= MAX_JOINTS:
            raise ValueError(f"n_joints must be an integer in 1..{MAX_JOINTS}, got {n_joints!r}")
        self.n_joints = n_joints
        self.params = params
        bias0, floor = params.per_joint(n_joints)
        self._floor = floor
        self._joints = [_Joint(params, b) for b in bias0]
        self._omega = section_omega(params.filter_cutoff_hz, params.filter_order)
        self._guard = params.bias_guard is BiasGuard.COMMITTED_IDENT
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
        self._pre_learning: tuple[JointSensitivity, ...] | None = None
        # counters
        self._samples = 0
        self._rejected = 0
        self._gaps = 0
        self._ignored_requests = 0
        self._last: Decision | None = None

    # --- public API ------------------------------------------------------------------------
    def step(self, sample: Sample) -> Decision:
        return self._step(
            sample.t, sample.measured, sample.model, sample.adapt_request, sample.cycle_start
        )

    def step_values(
        self,
        t: float,
        measured: Sequence[float],
        model: Sequence[float],
        adapt_request: bool = False,
        cycle_start: bool = False,
    ) -> Decision:
        """:meth:`step` without building a :class:`Sample` (the replay and daemon hot path)."""
        return self._step(t, measured, model, adapt_request, cycle_start)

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
        if self.sensitivity in (SensitivityState.INIT, SensitivityState.LEARNING):
            assert self._pre_learning is not None
            return DetectorState(self._pre_learning, self.bias_generation, True)
        return DetectorState(
            tuple(j.bias.snapshot() for j in self._joints), self.bias_generation, False
        )

    def restore_state(self, state: DetectorState) -> None:
        if len(state.joints) != self.n_joints:
            raise ValueError(
                f"state has {len(state.joints)} joints, detector has {self.n_joints}"
            )
        for joint, s in zip(self._joints, state.joints, strict=True):
            joint.bias.restore(s)
        self.bias_generation = state.bias_generation
        self.sensitivity = SensitivityState.IDLE

    def run_batch(
        self,
        t: npt.ArrayLike,
        measured: npt.ArrayLike,
        model: npt.ArrayLike,
        adapt_request: npt.ArrayLike | None = None,
        cycle_start: npt.ArrayLike | None = None,
    ) -> BatchResult:
        """Run recorded arrays (t: (N,), measured/model: (N, n)) through the same kernel."""
        import numpy as np

        t_arr = np.asarray(t, dtype=float)
        i_arr = np.asarray(measured, dtype=float)
        m_arr = np.asarray(model, dtype=float)
        n = len(t_arr)
        if i_arr.shape != (n, self.n_joints) or m_arr.shape != (n, self.n_joints):
            raise ValueError(
                f"expected measured and model of shape ({n}, {self.n_joints}), "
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
        )

    def _step(
        self,
        t: float,
        measured: Sequence[float],
        model: Sequence[float],
        adapt_request: bool,
        cycle_start: bool,
    ) -> Decision:
        n = self.n_joints
        # Bad input never enters the state.
        if len(measured) != n or len(model) != n or not -math.inf < t < math.inf:
            return self._reject(t)
        # NaN fails both comparisons; inf and absurd values fail the bound.
        for v in measured:
            if not -MAX_ABS_CURRENT_A <= v <= MAX_ABS_CURRENT_A:
                return self._reject(t)
        for v in model:
            if not -MAX_ABS_CURRENT_A <= v <= MAX_ABS_CURRENT_A:
                return self._reject(t)
        t_last = self._t_last
        if t_last is not None and t <= t_last:
            return self._reject(t)
        self._samples += 1
        p = self.params
        joints = self._joints

        # Start, gap (a documented rule: restart the chain, keep the learning) or normal step.
        start = t_last is None
        if not start and t - t_last > p.max_gap_s:  # type: ignore[operator]
            self._gaps += 1
            start = True
        if start:
            for j, joint in enumerate(joints):
                joint.reset_chain()
                joint.filt_i.reset(measured[j])
                joint.filt_m.reset(model[j])
            self._warm_until = t + p.warmup_s
            dt = 0.0
            inv_dt = 0.0
        else:
            dt = t - t_last  # type: ignore[operator]
            if dt != self._last_dt:
                self._last_dt = dt
                self._gain = section_gain(self._omega, dt)
                self._noise_w = 1.0 - math.exp(-dt / p.noise_tau_s)
                self._inv_dt = 1.0 / dt
            inv_dt = self._inv_dt
        self._t_last = t
        warming = t < self._warm_until

        self._advance_sensitivity(t, adapt_request, cycle_start)

        gain = self._gain
        noise_w = self._noise_w
        steady_didm = p.steady_didm_aps
        steady_ddidm = p.steady_ddidm_aps2
        sync_ratio = p.moving_sync_ratio
        alpha = p.alpha
        delay = p.estimator_delay_s
        filtered = p.residue_filtered
        guard = self._guard
        steady_only = p.noise_steady_only

        floor = self._floor
        freeze_hold = p.freeze_hold_s
        freeze_max = p.freeze_max_s
        horizon = t - delay
        learn_bias = not warming
        residues: list[float] = []
        motions: list[MotionState] = []
        collision: list[bool] = []
        s_colls: list[float] = []
        s_idents: list[float] = []
        m_errs: list[float] = []
        biases: list[float] = []
        for j in range(n):
            joint = joints[j]
            # 1. pre-processing and residue
            fi = joint.filt_i
            fm = joint.filt_m
            if start:
                i_f = fi.output
                m_f = fm.output
            else:
                i_f = fi.update(measured[j], gain)
                m_f = fm.update(model[j], gain)
            r = i_f - m_f if filtered else measured[j] - model[j]  # eq. 1
            abs_r = r if r >= 0.0 else -r
            # 2. motion FSM and its noise bounds
            d_i = fi.derivative(inv_dt)
            d_m = fm.derivative(inv_dt)
            state = joint.monitor.update(
                d_i, d_m, fm.second_derivative(inv_dt), steady_didm, steady_ddidm, sync_ratio
            )
            frozen = joint.frozen
            if not (frozen or start) and (
                state is STEADY or (not steady_only and state is not IMPULSE)
            ):
                joint.monitor.learn(d_i - d_m, noise_w, clip=not warming)
            # 3. m̂err from the residue delayed by estimator_delay_s (D1)
            dq = joint.delay
            dq.append((t, abs_r, state is STEADY))
            estimator = joint.estimator
            while dq[0][0] <= horizon:
                ts, d_abs, d_steady = dq.popleft()
                if ts < joint.freeze_start or ts >= joint.freeze_end:
                    estimator.ingest(ts, d_abs, d_steady)
                if not dq:
                    break
            m_err = estimator.estimate
            # 4. bias-estimation block and thresholds
            bias = joint.bias
            # eqs. 12–16; the parallel test is "defined as in (3)", so it too skips MOVING
            s_ident = bias.update(
                t, dt, abs_r, m_err, learn_bias and not frozen and state is not MOVING
            )
            b = bias.coll_bias
            if guard and bias.learned and bias.committed > b:
                b = bias.committed  # D6: S_coll never below the committed S_ident
            if b < floor[j]:
                b = floor[j]
            s_coll = alpha * (m_err + b)  # eqs. 4 and 17
            # 5. the collision test, skipped in MOVING (§3.2), and the freeze rule (D7)
            trip = not warming and state is not MOVING and abs_r > s_coll  # eq. 3
            if trip:
                self._on_trip(joint, t, delay)
            elif frozen and (
                t - joint.freeze_last >= freeze_hold or t - joint.freeze_first >= freeze_max
            ):
                joint.frozen = False
                joint.freeze_end = t
            elif joint.relearning and t - joint.freeze_last >= freeze_hold:
                joint.relearning = False
            residues.append(r)
            motions.append(state)
            collision.append(trip)
            s_colls.append(s_coll)
            s_idents.append(s_ident)
            m_errs.append(m_err)
            biases.append(b)

        decision = Decision(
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
        )
        self._last = decision
        return decision

    def _on_trip(self, joint: _Joint, t: float, delay: float) -> None:
        """D7: a trip freezes the joint's learning, bounded by freeze_max_s per episode."""
        joint.freeze_last = t
        joint.bias.rollback()  # the collision's ramp is not learned as Coll_ident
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
                self._pre_learning = tuple(j.bias.snapshot() for j in self._joints)
                self._learn_t0 = t
                self._learn_markers = 1 if cycle_start else 0
                for joint in self._joints:
                    joint.bias.service_init()
            elif service is Service.SET:
                for joint in self._joints:
                    joint.bias.service_set()
                self.bias_generation += 1
                self._pre_learning = None
            else:
                for joint in self._joints:
                    joint.bias.service_adapt()
        self.sensitivity = new_state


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

    @classmethod
    def from_decisions(cls, decisions: Sequence[Decision], n_joints: int) -> BatchResult:
        import numpy as np

        def col(name: str, dtype: Any) -> np.ndarray[Any, Any]:
            return np.array([getattr(d, name) for d in decisions], dtype=dtype).reshape(
                len(decisions), n_joints
            )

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
        )
