"""A synthetic cyclic n-joint robot signal for detector tests and the detector-quality figures.

It is not the simulator (``vcs_edge.sim``); it is a small, fast, fully controlled stand-in with the
effects that matter to the detector:

* a cyclic program of point-to-point moves with smooth (sin²) acceleration pulses, cruise phases
  and dwells, so every joint passes through steady, moving and reversing phases;
* a controller model I_DM (eq. 2) with wrong inertia and gravity gains, 75 % of the inertial
  coupling and a mis-estimated friction; the true current has all of them;
* a friction that warms up (drift), a first-order current-loop lag, Gaussian sensor noise and 1 mA
  quantisation on the measured current, 1 mA quantisation on the model current;
* collisions as torque ramps (20 ms by default) spread over several joints, placed in a chosen
  phase of the main joint: ``steady`` (a dwell), ``moving`` (inside an acceleration pulse) or
  ``reversing`` (where I_DM's slope changes sign, the peak of a pulse).

Time stamps may carry jitter. Everything is seeded and deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CYCLE_S = 4.0
BASE_RATE_HZ = 10_000.0  # the "continuous" world is integrated on this grid


@dataclass(frozen=True)
class Collision:
    t0: float
    phase: str
    joints: tuple[int, ...]  # 0-based joints that feel the contact
    peak_a: tuple[float, ...]  # signed peak current per joint in ``joints``
    ramp_s: float = 0.02
    hold_s: float = 0.3


@dataclass(frozen=True)
class SyntheticRun:
    t: np.ndarray
    measured: np.ndarray
    feedforward: np.ndarray
    cycle_start: np.ndarray
    collisions: tuple[Collision, ...]
    rate_hz: float
    extra: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class RobotModel:
    """Per-joint gains of the synthetic arm (A per rad/s², A, A, A per rad/s)."""

    inertia: tuple[float, ...] = (3.0, 4.0, 2.5, 0.8, 0.6, 0.3)
    gravity: tuple[float, ...] = (0.0, 6.0, 3.5, 0.0, 0.8, 0.0)
    coulomb: tuple[float, ...] = (0.6, 0.8, 0.5, 0.25, 0.2, 0.12)
    viscous: tuple[float, ...] = (0.4, 0.5, 0.3, 0.12, 0.1, 0.05)
    amplitude: tuple[float, ...] = (1.2, 0.8, 1.0, 1.5, 1.2, 2.0)  # rad per move


def _profile(t: np.ndarray, amplitude: float, offset: float) -> tuple[np.ndarray, ...]:
    """q, qd, qdd of one joint's cyclic program on the base grid.

    Per cycle: move out (1.4 s: 0.35 s accel pulse, cruise, 0.35 s decel pulse), dwell, move back,
    dwell. ``offset`` shifts the joint's program within the cycle.
    """
    move_s, pulse_s = 1.4, 0.35
    starts = (0.2, 2.2)
    cruise_v = amplitude / (move_s - pulse_s)  # area of a sin² pulse is A·T/2 → v·(T_move − T_p)
    a_peak = 2.0 * cruise_v / pulse_s
    tau = np.mod(t - offset, CYCLE_S)
    qdd = np.zeros_like(t)
    for k, s0 in enumerate(starts):
        sign = 1.0 if k == 0 else -1.0
        x = tau - s0
        up = (x >= 0) & (x < pulse_s)
        qdd[up] += sign * a_peak * np.sin(np.pi * x[up] / pulse_s) ** 2
        x2 = x - (move_s - pulse_s)
        down = (x2 >= 0) & (x2 < pulse_s)
        qdd[down] -= sign * a_peak * np.sin(np.pi * x2[down] / pulse_s) ** 2
    dt = t[1] - t[0]
    qd = np.cumsum(qdd) * dt
    q = np.cumsum(qd) * dt
    return q, qd, qdd


def _first_order_lag(x: np.ndarray, a: float, block: int = 256) -> np.ndarray:
    """y[k] = y[k−1] + a·(x[k] − y[k−1]), y[−1] = x[0], column-wise, in closed form per block.

    Within a block of m samples, y[k0+m] = r^(m+1)·y[k0−1] + a·Σ_i r^(m−i)·x[k0+i] with
    r = 1 − a; blocks keep r^(−i) far from overflow.
    """
    r = 1.0 - a
    out = np.empty_like(x)
    prev = x[0].copy()
    steps = np.arange(block)
    for k0 in range(0, len(x), block):
        chunk = x[k0 : k0 + block]
        m = steps[: len(chunk), None]
        weighted = np.cumsum(chunk * r ** (-m), axis=0)
        out[k0 : k0 + len(chunk)] = r ** (m + 1) * prev + a * r**m * weighted
        prev = out[k0 + len(chunk) - 1]
    return out


def _phase_times(qdd: np.ndarray, t: np.ndarray, t_min: float) -> dict[str, float]:
    """A candidate onset time for each phase of one joint, after ``t_min``."""
    mask = t >= t_min
    idx0 = int(np.argmax(mask))
    a = np.abs(qdd[idx0:])
    tt = t[idx0:]
    peak = a.max()
    # steady: a dwell, well inside (no acceleration for 0.2 s either side)
    quiet = a < 1e-9
    n_half = int(0.2 * BASE_RATE_HZ)
    steady_t = None
    run = 0
    for k, qv in enumerate(quiet):
        run = run + 1 if qv else 0
        if run == 2 * n_half:
            steady_t = float(tt[k - n_half])
            break
    moving_idx = int(np.argmax(a > 0.5 * peak))  # rising edge of a pulse: I_DM changes fast
    # reversing: the pulse's peak, where d(I_DM)/dt changes sign
    k = moving_idx
    while k + 1 < len(a) and a[k + 1] >= a[k]:
        k += 1
    return {
        "steady": steady_t if steady_t is not None else float(tt[0]),
        "moving": float(tt[moving_idx]),
        "reversing": float(tt[k]),
    }


def make_run(
    *,
    rate_hz: float = 1000.0,
    duration_s: float = 40.0,
    n_joints: int = 6,
    seed: int = 0,
    collisions: tuple[tuple[str, int, float], ...] = (),
    ramp_s: float = 0.02,
    drift: float = 0.5,
    drift_tau_s: float = 30.0,
    noise_a: float = 0.015,
    jitter_s: float = 0.0,
    robot: RobotModel | None = None,
    model_error: float = 0.12,
) -> SyntheticRun:
    """Build one run.

    ``collisions`` lists ``(phase, main_joint, peak_A)``; the k-th is placed in cycle 4 + 2k or
    later (three collision-free cycles first, as in the paper's experiments). ``drift`` is the
    relative friction excess at t = 0 that decays with ``drift_tau_s`` (a warm-up).
    """
    rng = np.random.default_rng(seed)
    robot = robot or RobotModel()
    nj = n_joints
    reps = -(-nj // len(robot.inertia))

    def gains(values: tuple[float, ...]) -> np.ndarray:
        return np.array((values * reps)[:nj])

    inertia = gains(robot.inertia)
    gravity = gains(robot.gravity)
    coulomb = gains(robot.coulomb)
    viscous = gains(robot.viscous)
    amplitude = gains(robot.amplitude)

    tb = np.arange(0.0, duration_s + 0.5, 1.0 / BASE_RATE_HZ)
    q = np.empty((len(tb), nj))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    for j in range(nj):
        q[:, j], qd[:, j], qdd[:, j] = _profile(tb, amplitude[j], 0.08 * j)
    phi = rng.uniform(-0.5, 0.5, nj)

    # The controller's model: inertia and gravity gains off by up to ±model_error, friction off.
    err_in = 1.0 + rng.uniform(-model_error, model_error, nj)
    err_g = 1.0 + rng.uniform(-model_error, model_error, nj)
    err_f = rng.uniform(0.5, 1.2, nj)
    smooth_sign = np.tanh(qd / 0.02)
    gravity_term = gravity * np.cos(q + phi)
    friction_model = err_f * (coulomb * smooth_sign + viscous * qd)
    model = inertia * err_in * qdd + gravity_term * err_g + friction_model
    warm = 1.0 + drift * np.exp(-tb / drift_tau_s)[:, None]
    # Inertial coupling from the neighbouring joint; the model has 75 % of it (M̂ is imperfect).
    coupling = 0.08 * np.roll(inertia * qdd, 1, axis=1)
    model = model + 0.75 * coupling
    ripple = 0.03 * np.sin(7.0 * q)  # position-dependent ripple (cogging, transmission)
    true = inertia * qdd + gravity_term + warm * (coulomb * smooth_sign + viscous * qd)
    true = true + coupling + ripple

    placed: list[Collision] = []
    contact = np.zeros_like(true)
    for k, (phase, main, peak) in enumerate(collisions):
        t_min = (4 + 2 * k) * CYCLE_S + 0.05
        t0 = _phase_times(qdd[:, main], tb, t_min)[phase]
        others = [j for j in range(nj) if j != main]
        extra_joints = tuple(int(j) for j in rng.choice(others, size=min(2, len(others)),
                                                        replace=False))
        joints = (main, *extra_joints)
        peaks = (peak, *(float(peak * rng.uniform(0.3, 0.8) * rng.choice([-1, 1]))
                         for _ in extra_joints))
        c = Collision(t0=t0, phase=phase, joints=joints, peak_a=peaks, ramp_s=ramp_s)
        placed.append(c)
        x = tb - t0
        shape = np.clip(x / ramp_s, 0.0, 1.0) - np.clip((x - c.hold_s) / ramp_s, 0.0, 1.0)
        for j, pk in zip(joints, peaks, strict=True):
            contact[:, j] += pk * shape
    true = true + contact

    # Current loop: first-order lag of 2 ms on the base grid.
    meas = _first_order_lag(true, 1.0 - np.exp(-(1.0 / BASE_RATE_HZ) / 0.002))

    # Sample at the requested rate, with jitter on the time stamps.
    n = int(duration_s * rate_hz)
    ts = np.arange(n) / rate_hz
    if jitter_s > 0:
        ts = ts + rng.uniform(-jitter_s, jitter_s, n)
        ts[0] = 0.0
        ts = np.maximum.accumulate(ts + np.arange(n) * 1e-9)
    idx = np.clip(np.round(ts * BASE_RATE_HZ).astype(int), 0, len(tb) - 1)
    measured = meas[idx] + rng.normal(0.0, noise_a, (n, nj))
    measured = np.round(measured, 3)  # 1 mA quantisation
    model_s = np.round(model[idx], 3)
    phase_in_cycle = np.mod(ts, CYCLE_S)
    cycle_start = np.zeros(n, dtype=bool)
    cycle_start[1:] = phase_in_cycle[1:] < phase_in_cycle[:-1]
    cycle_start[0] = True
    return SyntheticRun(
        t=ts,
        measured=measured,
        feedforward=model_s,
        cycle_start=cycle_start,
        collisions=tuple(placed),
        rate_hz=rate_hz,
        extra={"contact": contact[idx]},
    )
