"""The generalised-momentum residual observer (De Luca et al.), the classic model-based baseline.

Robot dynamics with the controller's model (the hats) and an external torque τ_ext:

    M(q) q̈ + C(q, q̇) q̇ + g(q) + τ_F = τ_m + τ_ext.

With p = M(q) q̇ and Ṁ = C + Cᵀ (skew-symmetry), ṗ = τ_m + Cᵀ(q, q̇) q̇ − g(q) − τ_F + τ_ext, and the
residual of A. De Luca and R. Mattone, "Sensorless robot collision detection and hybrid
force/motion control", ICRA 2005, and A. De Luca, A. Albu-Schäffer, S. Haddadin, G. Hirzinger,
"Collision detection and safe reaction with the DLR-III lightweight manipulator arm", IROS 2006
(eq. 4 there), is

    r(t) = K_O (p(t) − p(0) − ∫₀ᵗ (τ_m − β(q, q̇) − F̂(q̇) + r) ds),   β = g − Cᵀ q̇,

so that ṙ = K_O (τ_ext − r): each component of r is τ_ext through a first-order low-pass of
bandwidth K_O, with no acceleration needed (the reason the paper's §1.1 calls it the ROB method).

β from MuJoCo: MuJoCo's ``qfrc_bias`` is n(q, q̇) = C q̇ + g, and Cᵀq̇ = (Ṁ − C) q̇, so

    β = g − Cᵀ q̇ = g + C q̇ − Ṁ q̇ = n(q, q̇) − Ṁ(q) q̇.

Ṁ q̇ = (Σ_k ∂M/∂q_k q̇_k) q̇ is the derivative of M along the direction of q̇, taken here by a
central difference in configuration space (two extra mass-matrix evaluations per sample; no time
differencing, so it is exact up to O(ε²) at every sample rate). ``tests/bench/test_baselines.py``
checks β against the independent Lagrangian identity (Cᵀ q̇)_i = ∂T/∂q_i, T = ½ q̇ᵀ M q̇.

The controller's model is rebuilt exactly as the simulator builds it for I_DM (perturbed link
masses and inertias, the declared payload, known rotor inertias; Coulomb + viscous friction off
by ``friction_error_pct``, smoothed sign tanh(q̇/0.002)), and :func:`check_against_feedforward`
verifies it reproduces the recorded I_DM.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

FloatArray = np.ndarray[Any, np.dtype[np.floating[Any]]]
# (q, q̇) -> (M (n, n), β (n,)), the model terms the observer needs at one sample
Dynamics = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]

MODEL_SIGN_VELOCITY = 0.002  # rad/s, the controller's smoothed sign() (vcs_edge.sim.simulation)
_DIRECTION_STEP = 1e-4  # rad, central-difference step for Ṁ q̇ along q̇ (O(ε²) truncation)


@dataclass(frozen=True)
class ControllerModel:
    """The controller's imperfect model of the arm: MuJoCo model, friction, drive constants."""

    model: Any
    coulomb: FloatArray  # N·m, modelled Coulomb friction per joint
    viscous: FloatArray  # N·m·s/rad, modelled viscous friction per joint
    k_torque: FloatArray  # N·m of joint torque per A of motor current (gear · K_I)

    @property
    def n_joints(self) -> int:
        return len(self.k_torque)

    def friction(self, qd: FloatArray) -> FloatArray:
        """F̂(q̇): the same friction model the controller's feedforward uses."""
        out: FloatArray = self.coulomb * np.tanh(qd / MODEL_SIGN_VELOCITY) + self.viscous * qd
        return out


def controller_model(config: Any) -> ControllerModel:
    """Rebuild the controller's model of a :class:`vcs_edge.sim.SimConfig`, as the sim does."""
    from vcs_edge.sim._deps import load_mujoco
    from vcs_edge.sim.arms import arm_spec
    from vcs_edge.sim.cell import build_controller_model
    from vcs_edge.sim.params import FrictionModel

    mj = load_mujoco()
    arm = arm_spec(config.arm)
    payload = config.payload if config.payload is not None else arm.payload
    declared = payload.with_mass_error(config.model_error.payload_error_pct)
    model = build_controller_model(mj, arm, declared, config.model_error)
    friction = [f.scaled(config.effects.friction_scale) for f in arm.friction]
    err = config.model_error
    scale = 0.0 if err.friction is FrictionModel.NONE else 1.0 + err.friction_error_pct / 100.0
    return ControllerModel(
        model=model,
        coulomb=np.array([f.coulomb for f in friction]) * scale,
        viscous=np.array([f.viscous for f in friction]) * scale,
        k_torque=np.array([d.current_to_joint_torque for d in arm.drives]),
    )


class MujocoDynamics:
    """M̂(q) and β̂(q, q̇) = n̂(q, q̇) − Ṁ̂ q̇ from a MuJoCo model (the controller's)."""

    def __init__(self, model: Any) -> None:
        from vcs_edge.sim._deps import load_mujoco

        self._mj = load_mujoco()
        self._model = model
        self._data = self._mj.MjData(model)
        self._n = int(model.nv)
        self._full = np.zeros((self._n, self._n))

    def mass(self, q: FloatArray) -> FloatArray:
        mj, d = self._mj, self._data
        d.qpos[:] = q
        mj.mj_kinematics(self._model, d)
        mj.mj_comPos(self._model, d)
        mj.mj_crb(self._model, d)  # composite rigid body: fills qM
        mj.mj_fullM(self._model, d, self._full)
        return self._full.copy()

    def bias(self, q: FloatArray, qd: FloatArray) -> FloatArray:
        """n(q, q̇) = C q̇ + g (MuJoCo's qfrc_bias, recursive Newton-Euler with q̈ = 0)."""
        mj, d = self._mj, self._data
        d.qpos[:] = q
        d.qvel[:] = qd
        mj.mj_kinematics(self._model, d)
        mj.mj_comPos(self._model, d)
        mj.mj_comVel(self._model, d)
        out = np.zeros(self._n)
        mj.mj_rne(self._model, d, 0, out)
        return out

    def __call__(self, q: FloatArray, qd: FloatArray) -> tuple[FloatArray, FloatArray]:
        m = self.mass(q)
        speed = float(np.linalg.norm(qd))
        mdot_qd = np.zeros(self._n)
        if speed > 0.0:
            u = qd / speed  # unit direction: the step is ε rad whatever the speed
            dm = (self.mass(q + _DIRECTION_STEP * u) - self.mass(q - _DIRECTION_STEP * u)) / (
                2.0 * _DIRECTION_STEP
            )
            mdot_qd = speed * (dm @ qd)  # Ṁ q̇ = (dM/ds along u)·|q̇|·q̇
        return m, self.bias(q, qd) - mdot_qd  # β = n − Ṁ q̇


@dataclass(frozen=True)
class ObserverTerms:
    """Per-sample model terms of the observer, independent of the gain K_O (so it can be swept)."""

    p: FloatArray  # (N, n) generalised momentum M̂(q) q̇, N·m·s
    beta: FloatArray  # (N, n) β̂(q, q̇) = ĝ − Ĉᵀ q̇, N·m
    friction: FloatArray  # (N, n) F̂(q̇), N·m
    tau: FloatArray  # (N, n) motor torque gear·K_I·I (measured current), N·m


def observer_terms(
    dynamics: Dynamics,
    q: FloatArray,
    qd: FloatArray,
    tau: FloatArray,
    friction: Callable[[FloatArray], FloatArray],
) -> ObserverTerms:
    """Evaluate p, β, F̂ at every sample (the expensive part: three mass matrices per sample)."""
    n_samples, n = q.shape
    p = np.empty((n_samples, n))
    beta = np.empty((n_samples, n))
    for k in range(n_samples):
        m, b = dynamics(q[k], qd[k])
        p[k] = m @ qd[k]
        beta[k] = b
    return ObserverTerms(p=p, beta=beta, friction=friction(qd), tau=np.asarray(tau, float))


def residual(t: FloatArray, terms: ObserverTerms, k_o: float) -> FloatArray:
    """The residual r (N, n) in N·m, r[0] = 0 (the observer starts with the robot at rest).

    Sample convention of the simulator: q_k, q̇_k are read at t_k, and the measured current of
    sample k is the drive's current at the end of cycle k, i.e. the torque over [t_k, t_k+1].
    So r_k+1 uses I_k and q_k+1; :func:`aligned` puts it on row k, the detector's convention
    (a decision on row k is known at t_k+1).

    Discretisation: over one interval the momentum balance gives the mean external torque
    τ̄_ext = (p_k+1 − p_k)/T − (τ_k − β̄ − F̂̄) (trapezoid on β and F̂, which change with q, q̇),
    and ṙ = K_O (τ_ext − r) is integrated exactly for a constant τ̄_ext (zero-order hold), so the
    observer has the continuous one's bandwidth at every rate and is stable for any K_O·T.
    """
    p, beta, fr, tau = terms.p, terms.beta, terms.friction, terms.tau
    n_samples = len(t)
    r = np.zeros_like(p)
    if n_samples < 2:
        return r
    dt = np.diff(t)
    ext = (
        np.diff(p, axis=0) / dt[:, None]
        - tau[:-1]
        + 0.5 * (beta[:-1] + beta[1:])
        + 0.5 * (fr[:-1] + fr[1:])
    )
    decay = np.exp(-k_o * dt)
    for k in range(n_samples - 1):
        r[k + 1] = decay[k] * r[k] + (1.0 - decay[k]) * ext[k]
    return r


def aligned(r: FloatArray) -> FloatArray:
    """The residual on the detector's row convention: row k holds r_k+1, the first value that
    knows cycle k (I_k, q_k+1), known at t_k+1 like the detector's decision on row k. Scored
    unshifted, a trip on the first-contact row would be a pre-contact value counted as a
    detection, and every detection would be charged one period too many. The last row repeats
    (nothing is known after the run)."""
    if len(r) < 2:
        return r.copy()
    return np.concatenate([r[1:], r[-1:]], axis=0)


def check_against_feedforward(
    cm: ControllerModel,
    q_ref: FloatArray,
    qd_ref: FloatArray,
    qdd_ref: FloatArray,
    idm: FloatArray,
) -> float:
    """Largest |I_DM(rebuilt model) − I_DM(recorded)| in A over the given reference rows.

    The rebuilt model must reproduce the simulator's feedforward (eq. 2) to rounding, or the
    observer would not be fed "the controller's model".
    """
    from vcs_edge.sim._deps import load_mujoco

    mj = load_mujoco()
    data = mj.MjData(cm.model)
    worst = 0.0
    for k in range(len(q_ref)):
        data.qpos[:] = q_ref[k]
        data.qvel[:] = qd_ref[k]
        data.qacc[:] = qdd_ref[k]
        mj.mj_inverse(cm.model, data)
        tau = data.qfrc_inverse + cm.friction(qd_ref[k])
        worst = max(worst, float(np.max(np.abs(tau / cm.k_torque - idm[k]))))
    return worst if math.isfinite(worst) else math.inf
