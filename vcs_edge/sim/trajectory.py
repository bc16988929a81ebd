"""Motion programs: joint-space and Cartesian linear moves, sampled into a cyclic reference table.

A :class:`Program` is a start pose and a list of segments that must end where it started, so
that it can repeat forever. :func:`sample_program` turns it into q_d, q̇_d, q̈_d at the control
rate, once: every cycle then reads the same table (and the same feedforward), as a real
controller replays the same interpolated path each cycle.

Cartesian moves keep the tool pointing straight down; the joint reference comes from a
damped-least-squares IK on the controller's kinematics, with the exact chain rule
q̇ = q'(s)·ṡ, q̈ = q''(s)·ṡ² + q'(s)·s̈ (q' = J⁻¹·ẋ', q'' = −J⁻¹·J̇'·q').
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vcs_edge.errors import ConfigError, VcsEdgeError
from vcs_edge.sim.params import SMOOTH_RAMP, Profile

_MAX_JOINT_SPEED = 6.0  # rad/s: any faster reference step is an IK branch change
# Tool pointing down, tool x along base x: a half turn about x.
TOOL_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
_YZX = [1, 2, 0]
_ZXY = [2, 0, 1]
"""Row orders of a column-wise cross product: (a × b)_i = a_(i+1)·b_(i+2) − a_(i+2)·b_(i+1)."""
_EYE6 = np.eye(6)


def orientation_error(mat: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """The IK's rotation error of the frame ``mat`` from ``rot``: Σ_k mat[:, k] × rot[:, k] / 2.

    The three cross products at once: ``np.cross`` on 3-vectors costs ~20 µs of axis
    bookkeeping a call, which was most of a simulator's start-up. The same products, sums and
    order as ``np.cross``, so the result is its, bit for bit."""
    cross = mat[_YZX] * rot[_ZXY] - mat[_ZXY] * rot[_YZX]
    error: np.ndarray = 0.5 * (cross[:, 0] + cross[:, 1] + cross[:, 2])
    return error


class TrajectoryError(VcsEdgeError):
    """A program cannot be executed by the arm (IK failure, joint limit, bad closure)."""


def profile(kind: Profile, duration: float, tau: np.ndarray) -> tuple[np.ndarray, ...]:
    """s, ṡ, s̈ of a rest-to-rest time law from 0 to 1 over ``duration`` seconds."""
    u = np.clip(tau / duration, 0.0, 1.0)
    if kind is Profile.QUINTIC:
        s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
        sd = 30.0 * u**2 * (1.0 - u) ** 2 / duration
        sdd = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / duration**2
        return s, sd, sdd
    if kind is Profile.SMOOTH:
        return _smooth(SMOOTH_RAMP, duration, u)
    ramp = 0.25  # acceleration and deceleration phases: a quarter of the move each
    v = 1.0 / (1.0 - ramp)  # cruise velocity (normalised): the area of the trapezoid is 1
    a = v / ramp
    s = np.where(
        u < ramp,
        0.5 * a * u**2,
        np.where(
            u <= 1.0 - ramp, 0.5 * a * ramp**2 + v * (u - ramp), 1.0 - 0.5 * a * (1.0 - u) ** 2
        ),
    )
    sd = np.where(u < ramp, a * u, np.where(u <= 1.0 - ramp, v, a * (1.0 - u))) / duration
    sdd = np.where(u < ramp, a, np.where(u <= 1.0 - ramp, 0.0, -a)) / duration**2
    sdd = np.where((tau < 0.0) | (tau > duration), 0.0, sdd)
    return s, sd, sdd


def _smooth(ramp: float, duration: float, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """The jerk-limited cruise law: s̈ = A·sin²(π·u/ramp) over the first ``ramp`` of the move,
    a cruise at v = 1/(1 − ramp), and the mirror image at the end (u = τ/duration ∈ [0, 1]).

    Acceleration and jerk are continuous and zero at rest; the peak jerk is 2π·A/ramp.
    """
    v = 1.0 / (1.0 - ramp)
    peak = 2.0 * v / ramp  # A: the pulse's mean is half its peak, so A·ramp/2 = v
    w = 2.0 * math.pi / ramp

    def rise(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = np.clip(x, 0.0, ramp)
        s = peak * (x * x / 4.0 + (np.cos(w * x) - 1.0) / (2.0 * w * w))
        sd = peak * (x / 2.0 - np.sin(w * x) / (2.0 * w))
        sdd = peak * np.sin(0.5 * w * x) ** 2
        return s, sd, sdd

    s0, sd0, sdd0 = rise(u)
    s1, sd1, sdd1 = rise(1.0 - u)
    accel, decel = u < ramp, u > 1.0 - ramp
    s = np.where(accel, s0, np.where(decel, 1.0 - s1, 0.5 * v * ramp + v * (u - ramp)))
    sd = np.where(accel, sd0, np.where(decel, sd1, v)) / duration
    sdd = np.where(accel, sdd0, np.where(decel, -sdd1, 0.0)) / duration**2
    return s, sd, sdd


@dataclass(frozen=True)
class JointMove:
    target: tuple[float, ...]  # rad, or a TCP position (m, tool down) solved by IK
    duration: float  # s
    profile: Profile = Profile.QUINTIC


@dataclass(frozen=True)
class LinearMove:
    target: tuple[float, float, float]  # m, TCP position in the base frame, tool down
    duration: float  # s
    profile: Profile = Profile.TRAPEZOID


@dataclass(frozen=True)
class Dwell:
    duration: float  # s


Segment = JointMove | LinearMove | Dwell


@dataclass(frozen=True)
class Program:
    """A cyclic motion program. ``start`` is a TCP position (tool down) or a joint vector."""

    name: str
    start: tuple[float, ...]
    segments: tuple[Segment, ...]

    @property
    def cycle_time(self) -> float:
        return sum(seg.duration for seg in self.segments)


@dataclass(frozen=True)
class ReferenceTable:
    """One cycle of the reference at the control rate: row k is time k/rate after cycle start."""

    q: np.ndarray  # (N, n) rad
    qd: np.ndarray  # (N, n) rad/s
    qdd: np.ndarray  # (N, n) rad/s²
    tcp: np.ndarray  # (N, 3) m, reference TCP position (for placing obstacles)
    rate_hz: float

    @property
    def n_samples(self) -> int:
        return int(self.q.shape[0])

    @property
    def cycle_time(self) -> float:
        return self.n_samples / self.rate_hz


class Kinematics:
    """IK and Jacobians on a MuJoCo model's TCP site (the controller's copy of the arm)."""

    def __init__(self, mujoco: Any, model: Any, site: str, seed_q: tuple[float, ...]) -> None:
        self._mj = mujoco
        self._model = model
        self._data = mujoco.MjData(model)
        self._site = model.site(site).id
        self._body = int(model.site_bodyid[self._site])
        self._n = len(seed_q)
        self._seed = np.array(seed_q, dtype=float)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._lo = model.jnt_range[: self._n, 0].copy()
        self._hi = model.jnt_range[: self._n, 1].copy()

    @property
    def seed(self) -> np.ndarray:
        return self._seed.copy()

    def _update(self, q: np.ndarray) -> None:
        self._data.qpos[: self._n] = q
        self._mj.mj_kinematics(self._model, self._data)
        self._mj.mj_comPos(self._model, self._data)

    def tcp_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._update(q)
        return (
            self._data.site_xpos[self._site].copy(),
            self._data.site_xmat[self._site].reshape(3, 3).copy(),
        )

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6×n geometric Jacobian of the TCP (linear rows first)."""
        self._update(q)
        self._mj.mj_jacSite(self._model, self._data, self._jacp, self._jacr, self._site)
        return np.vstack([self._jacp[:, : self._n], self._jacr[:, : self._n]])

    def jacobian_dot(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """dJ/dt along the joint velocity ``qdot``."""
        self._update(q)
        self._data.qvel[:] = 0.0
        self._data.qvel[: self._n] = qdot
        self._mj.mj_comVel(self._model, self._data)
        point = self._data.site_xpos[self._site].copy()
        self._mj.mj_jacDot(self._model, self._data, self._jacp, self._jacr, point, self._body)
        return np.vstack([self._jacp[:, : self._n], self._jacr[:, : self._n]])

    def solve(self, target: np.ndarray, q0: np.ndarray, rot: np.ndarray = TOOL_DOWN) -> np.ndarray:
        """Joint vector placing the TCP at ``target`` with orientation ``rot``, started at q0."""
        q = q0.astype(float).copy()
        for _ in range(200):
            pos, mat = self.tcp_pose(q)
            err = np.concatenate([target - pos, orientation_error(mat, rot)])
            worst = float(np.max(np.abs(err)))
            if worst < 1e-11:
                break
            jac = self.jacobian(q)
            damping = 1e-6 if worst < 1e-3 else 1e-3
            step = jac.T @ np.linalg.solve(jac @ jac.T + damping * _EYE6, err)
            q += np.clip(step, -0.2, 0.2)
        else:
            raise TrajectoryError(
                f"IK does not converge for TCP target {np.round(target, 3).tolist()} m "
                "(outside the workspace or singular)"
            )
        return self._fit_range(q, q0)

    def _fit_range(self, q: np.ndarray, near: np.ndarray) -> np.ndarray:
        """The same pose with joints wrapped by 2π, or the flipped wrist, inside the ranges.

        A spherical wrist reaches every orientation twice: (q4, q5, q6) and
        (q4 + π, −q5, q6 + π). Of the candidates inside the ranges, the one nearest ``near``.
        """
        flipped = q.copy()
        flipped[3:6] += (math.pi, 0.0, math.pi)
        flipped[4] = -q[4]
        best: np.ndarray | None = None
        for candidate in (q, flipped):
            fitted = candidate.copy()
            for j in range(fitted.size):
                turns = np.round((near[j] - fitted[j]) / (2.0 * math.pi))
                for k in (turns, turns - 1.0, turns + 1.0):
                    value = fitted[j] + 2.0 * math.pi * k
                    if self._lo[j] - 1e-9 <= value <= self._hi[j] + 1e-9:
                        fitted[j] = value
                        break
            inside = np.all((fitted >= self._lo - 1e-9) & (fitted <= self._hi + 1e-9))
            if inside and (
                best is None or np.linalg.norm(fitted - near) < np.linalg.norm(best - near)
            ):
                best = fitted
        return best if best is not None else q

    def check_limits(self, q: np.ndarray, what: str) -> None:
        """Raise if any row of ``q`` (one vector or a table) leaves the joint ranges."""
        rows = np.atleast_2d(q)
        bad = np.argwhere((rows < self._lo - 1e-9) | (rows > self._hi + 1e-9))
        if bad.size:
            r, j = int(bad[0, 0]), int(bad[0, 1])
            raise TrajectoryError(
                f"{what}: joint {j + 1} at {math.degrees(rows[r, j]):.1f}° is outside its "
                f"range [{math.degrees(self._lo[j]):.0f}°, {math.degrees(self._hi[j]):.0f}°]"
            )


def _start_q(program: Program, kin: Kinematics) -> np.ndarray:
    if len(program.start) == 3:
        return kin.solve(np.array(program.start, dtype=float), kin.seed)
    if len(program.start) != kin.seed.size:
        raise ConfigError(f"program {program.name!r}: start must be xyz or a joint vector")
    return np.array(program.start, dtype=float)


def sample_program(program: Program, kin: Kinematics, rate_hz: float) -> ReferenceTable:
    """Sample one cycle of ``program`` at ``rate_hz``; raises TrajectoryError if unreachable."""
    period = 1.0 / rate_hz
    n_total = round(program.cycle_time * rate_hz)
    if abs(n_total * period - program.cycle_time) > 1e-9:
        raise ConfigError(
            f"program {program.name!r}: cycle time {program.cycle_time:g} s is not a whole "
            f"number of {period * 1e3:g} ms control periods"
        )
    n = kin.seed.size
    q_rows, qd_rows, qdd_rows, tcp_rows = [], [], [], []
    q = _start_q(program, kin)
    start_q = q.copy()
    for seg in program.segments:
        m = round(seg.duration * rate_hz)
        tau = np.arange(m) * period
        if isinstance(seg, Dwell):
            q_rows.append(np.tile(q, (m, 1)))
            qd_rows.append(np.zeros((m, n)))
            qdd_rows.append(np.zeros((m, n)))
            tcp_rows.append(np.tile(kin.tcp_pose(q)[0], (m, 1)))
            continue
        s, sd, sdd = profile(seg.profile, seg.duration, tau)
        if isinstance(seg, JointMove):
            target = np.array(seg.target, dtype=float)
            if target.size == 3:  # a joint-space move to a Cartesian pose (tool down)
                target = kin.solve(target, q)
            delta = target - q
            q_rows.append(q + s[:, None] * delta)
            qd_rows.append(sd[:, None] * delta)
            qdd_rows.append(sdd[:, None] * delta)
            tcp_rows.append(np.array([kin.tcp_pose(q + si * delta)[0] for si in s]))
            q = target
        else:
            p0 = kin.tcp_pose(q)[0]
            p1 = np.array(seg.target, dtype=float)
            dx = np.concatenate([p1 - p0, np.zeros(3)])  # dx/ds: straight line, fixed orientation
            qs = np.empty((m, n))
            qds = np.empty((m, n))
            qdds = np.empty((m, n))
            qi = q
            for k in range(m):
                qi = kin.solve(p0 + s[k] * (p1 - p0), qi)
                jac = kin.jacobian(qi)
                dq_ds = np.linalg.solve(jac, dx)
                d2q_ds2 = -np.linalg.solve(jac, kin.jacobian_dot(qi, dq_ds) @ dq_ds)
                qs[k], qds[k] = qi, dq_ds * sd[k]
                qdds[k] = d2q_ds2 * sd[k] ** 2 + dq_ds * sdd[k]
            q_rows.append(qs)
            qd_rows.append(qds)
            qdd_rows.append(qdds)
            tcp_rows.append(p0 + s[:, None] * (p1 - p0)[None, :])
            q = kin.solve(p1, qi)
        kin.check_limits(q, f"program {program.name!r}")
    if float(np.max(np.abs(q - start_q))) > 1e-6:
        raise ConfigError(f"program {program.name!r} does not end at its start pose")
    table = ReferenceTable(
        q=np.vstack(q_rows),
        qd=np.vstack(qd_rows),
        qdd=np.vstack(qdd_rows),
        tcp=np.vstack(tcp_rows),
        rate_hz=rate_hz,
    )
    kin.check_limits(table.q, f"program {program.name!r}")
    # a jump between rows means the IK changed branch (a wrist flip, a singularity)
    step = np.abs(np.diff(np.vstack([table.q, table.q[:1]]), axis=0))
    if float(np.max(step)) > _MAX_JOINT_SPEED * period + 1e-6:
        row, joint = np.unravel_index(int(np.argmax(step)), step.shape)
        raise TrajectoryError(
            f"program {program.name!r}: joint {joint + 1} jumps at {row * period:.3f} s "
            "(IK branch change or singularity on the path)"
        )
    return table
