"""The identical low-pass on I and I_DM (§3.2) and its analytic derivatives (filters.py).

Continuous-time reference: ``order`` identical sections dy/dt = ω(x − y), ω = section_omega.
Its magnitude is |H(jΩ)| = (1 + (Ω/ω)²)^(−N/2), its unit-step response the Erlang CDF
1 − e^(−ωt)·Σ_{m<N} (ωt)^m/m!.

Discrete bracket of a step (derived, used below): each section is updated with the *new* input
held over the elapsed interval. Section 1 is then exact for a step that appears at sample k0, as
if it had started at t_{k0−1}. Section m's input is held at its end-of-interval value, which for a
rising input is ≥ the continuous value over the interval and ≤ the continuous value one interval
later. By induction, with s = t_k − t_{k0−1} and dt_max the largest sample interval:

    Y_N(s) ≤ y_disc(t_k) ≤ Y_N(s + (N − 1)·dt_max)

(equality for N = 1). The same argument gives, for any input, a time *lead* of at most N·dt/2 on
average against the continuous filter: that is the only rate dependence, and the tolerance of the
rate tests below is derived from it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.unit.detector.helpers import cascade_gain, erlang_cdf
from vcs_edge.detector.filters import CascadeLowPass, section_gain, section_omega

ORDERS = (1, 2, 3, 4)
CUTOFF = 15.0


def run_filter(
    order: int, t: np.ndarray, x: np.ndarray, cutoff: float = CUTOFF, start: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Output, first and second derivative after each sample t[1:], starting at rest."""
    f = CascadeLowPass(cutoff, order)
    f.reset(start)
    y, dy, ddy = [], [], []
    for k in range(1, len(t)):
        dt = float(t[k] - t[k - 1])
        y.append(f.update(float(x[k]), section_gain(f.omega, dt)))
        dy.append(f.derivative(1.0 / dt))
        ddy.append(f.second_derivative(1.0 / dt))
    return np.array(y), np.array(dy), np.array(ddy)


def sine_amplitude(t: np.ndarray, y: np.ndarray, f_hz: float) -> tuple[float, float]:
    """Least-squares amplitude and phase of the f_hz component of y (plus an offset)."""
    w = 2.0 * math.pi * f_hz
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return math.hypot(a, b), math.atan2(b, a)


def test_section_omega_puts_the_cascade_minus_3db_at_the_cutoff() -> None:
    for order in ORDERS:
        w = section_omega(CUTOFF, order)
        omega_c = 2.0 * math.pi * CUTOFF
        assert (1.0 + (omega_c / w) ** 2) ** (-order / 2.0) == pytest.approx(
            1.0 / math.sqrt(2.0), rel=1e-12
        )


def test_section_gain_is_the_exact_first_order_discretisation() -> None:
    assert section_gain(100.0, 0.01) == pytest.approx(1.0 - math.exp(-1.0), rel=1e-15)
    assert section_gain(100.0, 0.0) == 0.0


@pytest.mark.parametrize("order", ORDERS)
def test_dc_gain_is_one(order: int) -> None:
    t = np.arange(0.0, 1.0, 1e-3)
    y, dy, ddy = run_filter(order, t, np.full_like(t, 2.5))
    assert y[-1] == pytest.approx(2.5, abs=1e-9)
    assert dy[-1] == pytest.approx(0.0, abs=1e-6)
    assert ddy[-1] == pytest.approx(0.0, abs=1e-3)
    # Started at rest on the input value, the output never moves (no start-up transient).
    f = CascadeLowPass(CUTOFF, order)
    f.reset(-3.25)
    for _ in range(50):
        assert f.update(-3.25, 0.3) == -3.25
    assert f.derivative(1000.0) == 0.0
    assert f.second_derivative(1000.0) == 0.0


@pytest.mark.parametrize("order", ORDERS)
def test_minus_3db_at_cutoff_and_analytic_magnitude(order: int) -> None:
    fs = 20_000.0
    for f_in in (0.5 * CUTOFF, CUTOFF, 2.0 * CUTOFF):
        t = np.arange(0.0, 0.5 + 1.0 / fs / 2, 1.0 / fs)
        y, _, _ = run_filter(order, t, np.sin(2 * math.pi * f_in * t))
        tail = slice(len(y) // 2, None)  # transients (ω ≥ 94 rad/s) are gone after 0.25 s
        amp, _ = sine_amplitude(t[1:][tail], y[tail], f_in)
        assert amp == pytest.approx(cascade_gain(f_in, CUTOFF, order), rel=2e-3)
        if f_in == CUTOFF:
            assert 20 * math.log10(amp) == pytest.approx(-3.0103, abs=0.02)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("fs", [100.0, 2000.0])
def test_step_response_has_no_overshoot_and_is_bracketed(order: int, fs: float) -> None:
    dt = 1.0 / fs
    t = np.arange(0.0, 0.5, dt)
    x = np.where(np.arange(len(t)) >= 1, 1.0, 0.0)  # the step appears at sample k0 = 1
    y, _, _ = run_filter(order, t, x)
    assert np.all(np.diff(y) >= -1e-15), "the step response must be monotone"
    assert y.max() <= 1.0 + 1e-12, "no overshoot"
    w = section_omega(CUTOFF, order)
    for k, yk in enumerate(y, start=1):
        s = t[k] - t[0]  # time since t_{k0−1}
        lo = erlang_cdf(w * s, order)
        hi = erlang_cdf(w * (s + (order - 1) * dt), order)
        assert lo - 1e-12 <= yk <= hi + 1e-12, (k, lo, yk, hi)


@pytest.mark.parametrize("order", ORDERS)
def test_step_response_bracket_holds_under_jitter(order: int) -> None:
    rng = np.random.default_rng(order)
    dts = 2e-3 * rng.uniform(0.6, 1.4, 400)
    t = np.concatenate([[0.0], np.cumsum(dts)])
    x = np.where(np.arange(len(t)) >= 1, 1.0, 0.0)
    y, _, _ = run_filter(order, t, x)
    w = section_omega(CUTOFF, order)
    dt_max = float(dts.max())
    assert np.all(np.diff(y) >= -1e-15) and y.max() <= 1.0 + 1e-12
    for k, yk in enumerate(y, start=1):
        s = t[k] - t[0]
        lo = erlang_cdf(w * s, order)
        hi = erlang_cdf(w * (s + (order - 1) * dt_max), order)
        assert lo - 1e-12 <= yk <= hi + 1e-12


@pytest.mark.parametrize("order", ORDERS)
def test_analytic_derivatives_match_numerical_derivatives(order: int) -> None:
    """dy/dt = ω(y_{N−1} − y_N) is the derivative at t_k of the held-input section; a central
    difference of the output differs from it by O(ω·dt/2) of the signal's derivative."""
    fs = 40_000.0
    t = np.arange(0.0, 0.6, 1.0 / fs)
    x = np.sin(2 * math.pi * 3.0 * t) + 0.5 * np.sin(2 * math.pi * 7.0 * t + 1.0)
    y, dy, ddy = run_filter(order, t, x)
    tt = t[1:]
    tol = section_omega(CUTOFF, order) / fs + 2e-3  # relative, derived above
    inner = slice(int(0.3 * fs), -2)  # after the start-up transient, away from the ends
    num = np.gradient(y, tt)
    scale = np.abs(dy[inner]).max()
    assert scale > 5.0
    assert np.max(np.abs(dy[inner] - num[inner])) < tol * scale
    if order >= 2:
        num2 = np.gradient(dy, tt)
        scale2 = np.abs(ddy[inner]).max()
        assert np.max(np.abs(ddy[inner] - num2[inner])) < tol * scale2
    else:
        assert np.all(ddy == 0.0)


@pytest.mark.parametrize("order", ORDERS)
def test_same_response_at_100hz_and_2khz(order: int) -> None:
    """A slow continuous input: same amplitude, and outputs apart by at most the derived lead."""
    f_in = 2.0
    w_in = 2 * math.pi * f_in
    outs = {}
    for fs in (100.0, 2000.0):
        t = np.arange(0.0, 2.0 + 0.5 / fs, 1.0 / fs)
        x = np.sin(w_in * t) + 0.3
        y, _, _ = run_filter(order, t, x, start=0.3)
        outs[fs] = (t[1:], y)
    t_s, y_s = outs[100.0]
    t_f, y_f = outs[2000.0]
    tail_s = t_s >= 1.0
    tail_f = t_f >= 1.0
    amp_s, _ = sine_amplitude(t_s[tail_s], y_s[tail_s], f_in)
    amp_f, _ = sine_amplitude(t_f[tail_f], y_f[tail_f], f_in)
    gain = cascade_gain(f_in, CUTOFF, order)
    assert amp_f == pytest.approx(gain, rel=2e-3)
    assert amp_s == pytest.approx(amp_f, rel=5e-3)
    # At the common instants (every 10 ms), the difference is at most a lead of N·dt_slow/2.
    y_f_at = np.interp(t_s, t_f, y_f)
    lead_bound = order * (1 / 100.0) / 2
    bound = lead_bound * w_in * gain * 1.05 + 2e-3
    assert np.max(np.abs(y_s - y_f_at)[tail_s]) <= bound
    # ...and the 100 Hz output is the 2 kHz output shifted by a lead within [0, N·dt/2].
    shifts = np.linspace(0.0, lead_bound, 41)
    errs = [np.max(np.abs(y_s - np.interp(t_s + s, t_f, y_f))[tail_s & (t_s < 1.9)])
            for s in shifts]
    assert min(errs) < 0.01 * gain


@pytest.mark.parametrize("order", ORDERS)
def test_jittered_sampling_gives_the_uniform_response(order: int) -> None:
    rng = np.random.default_rng(10 + order)
    f_in = 2.0
    w_in = 2 * math.pi * f_in
    dts = 2e-3 * rng.uniform(0.5, 1.5, 1500)
    t_j = np.concatenate([[0.0], np.cumsum(dts)])
    y_j, _, _ = run_filter(order, t_j, np.sin(w_in * t_j))
    t_u = np.arange(0.0, t_j[-1] + 1e-4, 1e-4)
    y_u, _, _ = run_filter(order, t_u, np.sin(w_in * t_u))
    y_u_at = np.interp(t_j[1:], t_u[1:], y_u)
    tail = t_j[1:] >= 1.0
    gain = cascade_gain(f_in, CUTOFF, order)
    bound = order * float(dts.max()) / 2 * w_in * gain * 1.05 + 2e-3
    assert np.max(np.abs(y_j - y_u_at)[tail]) <= bound




@pytest.mark.parametrize("fs", [100.0, 500.0])
def test_derivative_of_a_ramp_is_its_slope_at_any_rate(fs: float) -> None:
    """Continuous cascade: the output of a ramp of slope s settles to slope s. The numerical
    derivative of the discrete output does so exactly; the analytic one must match it."""
    slope = 1.5
    t = np.arange(0.0, 1.0, 1.0 / fs)
    y, dy, _ = run_filter(2, t, slope * t)
    numerical = (y[-1] - y[-2]) * fs
    assert numerical == pytest.approx(slope, rel=1e-9)
    assert dy[-1] == pytest.approx(numerical, rel=0.05)
