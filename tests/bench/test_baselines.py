"""The baselines of ``bench.detection``: the constant threshold's residue and the momentum
observer of De Luca et al. at equation level (an analytic 1-DOF arm), then on MuJoCo."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from bench.baselines import constant, momentum
from vcs_edge.detector import Detector
from vcs_edge.synthetic import make_run

# -- baseline 1: the residue is the detector's own ------------------------------------------------


def test_filtered_residue_is_the_detectors_residue() -> None:
    run = make_run(rate_hz=500.0, seed=2, duration_s=4.0)
    ours = constant.filtered_residue(run.t, run.measured, run.feedforward)
    theirs = Detector(run.measured.shape[1]).run_batch(run.t, run.measured, run.feedforward).residue
    np.testing.assert_array_equal(ours, theirs)


# -- baseline 2: the observer on a 1-DOF arm with known dynamics ----------------------------------
# M(q) = a + b·cos q, g(q) = c·sin q; C q̇ = ½ M'(q) q̇², Cᵀq̇ = ½ M'(q) q̇² (1 DOF), so
# β = g − Cᵀq̇ = c·sin q + ½ b·sin q·q̇², and ṗ = τ + τ_ext − β.
A, B, C = 2.0, 0.5, 3.0
T = 1e-3
Run = dict[str, np.ndarray[Any, Any]]


def _mass(q: float) -> float:
    return A + B * math.cos(q)


def _beta(q: float, qd: float) -> float:
    return C * math.sin(q) + 0.5 * B * math.sin(q) * qd * qd


def _accel(q: float, qd: float, tau: float) -> float:
    # M q̈ + ½ M' q̇² + g = τ, with M' = −b·sin q
    return (tau + 0.5 * B * math.sin(q) * qd * qd - C * math.sin(q)) / _mass(q)


def _simulate(tau_ext: float, t_step: float, duration: float = 2.0) -> Run:
    """Sampled 1-DOF run under a digital controller (torque held over each period, as the
    simulator's drive current is), RK4 with 20 substeps per period; an external torque
    ``tau_ext`` from ``t_step`` on."""
    n = round(duration / T)
    q, qd = 0.0, 0.0
    out: Run = {k: np.zeros((n, 1)) for k in ("q", "qd", "tau")}
    h = T / 20
    for k in range(n):
        t = k * T
        q_ref = 0.8 * math.sin(2.0 * t)  # swings up to 1.6 rad/s: the Coriolis terms matter
        tau = -40.0 * (q - q_ref) - 6.0 * qd + C * math.sin(q)
        out["q"][k, 0], out["qd"][k, 0], out["tau"][k, 0] = q, qd, tau
        ext = tau_ext if t >= t_step - 1e-12 else 0.0
        for _ in range(20):
            k1 = (qd, _accel(q, qd, tau + ext))
            k2 = (qd + h / 2 * k1[1], _accel(q + h / 2 * k1[0], qd + h / 2 * k1[1], tau + ext))
            k3 = (qd + h / 2 * k2[1], _accel(q + h / 2 * k2[0], qd + h / 2 * k2[1], tau + ext))
            k4 = (qd + h * k3[1], _accel(q + h * k3[0], qd + h * k3[1], tau + ext))
            q += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            qd += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    out["t"] = np.arange(n) * T
    return out


def _dynamics(beta: Callable[[float, float], float], mass_scale: float) -> momentum.Dynamics:
    def dyn(q: momentum.FloatArray, qd: momentum.FloatArray) -> tuple[Any, Any]:
        return (np.array([[mass_scale * _mass(q[0])]]), np.array([beta(q[0], qd[0])]))

    return dyn


def _residual(
    run: Run,
    k_o: float,
    beta: Callable[[float, float], float] = _beta,
    mass_scale: float = 1.0,
) -> np.ndarray[Any, Any]:
    terms = momentum.observer_terms(
        _dynamics(beta, mass_scale), run["q"], run["qd"], run["tau"], np.zeros_like
    )
    return momentum.residual(run["t"], terms, k_o)[:, 0]


@pytest.fixture(scope="module")
def step_run() -> Run:
    return _simulate(tau_ext=4.0, t_step=1.0)


def test_residual_is_zero_with_a_perfect_model_and_no_contact(step_run: Run) -> None:
    r = _residual(step_run, k_o=50.0)
    assert np.max(np.abs(step_run["qd"])) > 1.0  # the arm really moves
    assert np.max(np.abs(r[:1000])) < 1e-4  # N·m, against torques of several N·m


def test_residual_converges_to_a_step_of_external_torque(step_run: Run) -> None:
    k_o = 50.0
    r = _residual(step_run, k_o)
    k1 = 1000  # the step starts at t = 1 s; r at sample k covers the torque up to t_k
    # first order: r = τ_ext (1 − e^{−K_O (t − t_step)})
    for dt_after in (0.5 / k_o, 1.0 / k_o, 3.0 / k_o):
        k = k1 + round(dt_after / T)
        assert r[k] == pytest.approx(4.0 * (1.0 - math.exp(-k_o * dt_after)), abs=2e-3)
    assert r[-1] == pytest.approx(4.0, abs=1e-3)


def test_the_wrong_beta_or_mass_shows_as_residual_without_contact(step_run: Run) -> None:
    # using n = C q̇ + g for β (i.e. forgetting −Ṁ q̇) leaves −M' q̇² in r: the test can fail
    def n_instead_of_beta(q: float, qd: float) -> float:
        return C * math.sin(q) - 0.5 * B * math.sin(q) * qd * qd

    assert np.max(np.abs(_residual(step_run, 50.0, beta=n_instead_of_beta)[:1000])) > 0.1
    # a 10 % inertia error is model error the threshold has to cover
    assert np.max(np.abs(_residual(step_run, 50.0, mass_scale=1.1)[:1000])) > 0.1


def test_residual_is_stable_and_exact_at_a_large_gain_period_product() -> None:
    # K_O·T = 5: an explicit Euler update r += K_O·T·(τ_ext − r) would diverge
    n, dt, k_o, d = 50, 0.01, 500.0, 2.0
    t = np.arange(n) * dt
    z = np.zeros((n, 1))
    # p constant, β = F̂ = 0, τ = −d: the momentum balance says τ_ext = d from the first interval
    terms = momentum.ObserverTerms(p=z, beta=z, friction=z, tau=np.full((n, 1), -d))
    r = momentum.residual(t, terms, k_o)[:, 0]
    assert r[0] == 0.0
    assert r[1] == pytest.approx(d * (1.0 - math.exp(-k_o * dt)))
    assert np.all(np.diff(r) >= 0.0) and np.all(r <= d)  # monotonic, no overshoot


# -- baseline 2 on MuJoCo: the controller model and β -------------------------------------------


@pytest.fixture(scope="module")
def ns12_model() -> momentum.ControllerModel:
    pytest.importorskip("mujoco")
    from vcs_edge.sim import build_config

    return momentum.controller_model(build_config("paper-left-right-eos", rate_hz=100.0))


def test_mujoco_beta_matches_the_lagrangian_identity(ns12_model: momentum.ControllerModel) -> None:
    """β = n − Ṁq̇ (the implementation) against β = g − ∂T/∂q, T = ½ q̇ᵀMq̇ (Cᵀq̇ = ∂T/∂q)."""
    dyn = momentum.MujocoDynamics(ns12_model.model)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = rng.uniform(-1.0, 1.0, 6)
        qd = rng.uniform(-1.5, 1.5, 6)
        m, beta = dyn(q, qd)
        np.testing.assert_allclose(m, m.T, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(m) > 0)
        g = dyn.bias(q, np.zeros(6))
        h = 1e-5
        grad_t = np.array(
            [
                0.5 * qd @ (dyn.mass(q + h * e) - dyn.mass(q - h * e)) @ qd / (2 * h)
                for e in np.eye(6)
            ]
        )
        expected = g - grad_t
        np.testing.assert_allclose(beta, expected, rtol=1e-6, atol=1e-6 * np.max(np.abs(g)))
        # and β is not simply n: the Coriolis terms at these speeds are visible
        assert np.max(np.abs(dyn.bias(q, qd) - beta)) > 1e-3


def test_rebuilt_controller_model_reproduces_the_simulators_feedforward() -> None:
    pytest.importorskip("mujoco")
    from vcs_edge.sim import Simulation

    sim = Simulation.from_scenario("paper-top-bottom-eos", rate_hz=100.0)
    rows = [sim.step() for _ in range(150)]
    ref = sim.reference
    k = np.arange(0, 150, 7)
    idm = np.array([rows[j].feedforward for j in k])
    cm = momentum.controller_model(sim.config)
    assert momentum.check_against_feedforward(cm, ref.q[k], ref.qd[k], ref.qdd[k], idm) < 1e-9
    # a different model seed is a different robot model: the check notices
    other = momentum.controller_model(
        Simulation.from_scenario("paper-top-bottom-eos", rate_hz=100.0, model_seed=7).config
    )
    assert momentum.check_against_feedforward(other, ref.q[k], ref.qd[k], ref.qdd[k], idm) > 1e-3


def test_aligned_residual_puts_the_first_value_that_knows_a_cycle_on_its_row() -> None:
    # A contact within cycle k0 is first seen by r_k0+1 (I_k0, q_k0+1): aligned, it is on row
    # k0, so a trip there is scored like the detector's (stop at t_k0 + T), and row k0 - 1 still
    # holds only pre-contact information.
    k0 = 5
    r = np.zeros((10, 2))
    r[k0 + 1 :, 1] = 1.0
    a = momentum.aligned(r)
    assert a.shape == r.shape
    assert np.flatnonzero(a[:, 1] > 0.5)[0] == k0
    assert np.all(a[:k0] == 0.0)
    assert a[-1, 1] == r[-1, 1]
