"""The simulation loop: one call of :meth:`Simulation.step` is one control cycle of the robot.

Per cycle k (period T):

1. the controller reads the encoders (q, q̇) and the reference row k of the cyclic program;
2. it commands ``i_cmd = I_DM,k + PID(q_d − q)``, clamped to the drive's current limit, where
   ``I_DM,k`` (eq. 2) is the controller's *imperfect* inverse dynamics of the reference,
   precomputed once per program;
3. the plant integrates T: each drive's actual current follows ``i_cmd`` through a first-order
   current-loop lag, the joint torque is gear·K_I·current, and MuJoCo adds rigid-body dynamics,
   the true payload, the true (drifting) friction and any contact;
4. the sample reports the controller's inputs at the start of the cycle (t, q, q̇, I_DM, cycle
   start) and the drive's and the cell's outputs over it: the measured current at its end
   (with sensor noise and quantisation) and the largest total contact force within it.

A stop (``request_stop``) takes effect at the start of the next cycle; its time ``stop_t``
minus the first contact time gives the detection time.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np

from vcs_edge.sim._deps import load_mujoco
from vcs_edge.sim.arms import ArmSpec, arm_spec
from vcs_edge.sim.cell import (
    OBSTACLE_CONAFFINITY,
    OBSTACLE_CONTYPE,
    Plant,
    build_controller_model,
    build_plant,
    calibrate_obstacle,
    contact_mass,
)
from vcs_edge.sim.collision import ForceRamp
from vcs_edge.sim.params import (
    FeedbackGains,
    FrictionModel,
    Pacing,
    StopCategory,
)
from vcs_edge.sim.run_config import SimConfig
from vcs_edge.sim.trajectory import Kinematics, ReferenceTable, sample_program

_FRICTION_UPDATE_PERIOD = 0.1  # s between thermal-drift updates of the plant's friction
_MODEL_SIGN_VELOCITY = 0.002  # rad/s: the controller's smoothed sign() in its Coulomb term
_NOISE_BLOCK = 4096  # noise samples drawn at a time (speed); the stream is the same per seed
_CAT1_SETTLE = 0.05  # s the cat-1 stop holds at standstill under control before drives-off


@dataclass(frozen=True, slots=True)
class SimSample:
    """One control cycle as the controller logs it (currents in A, angles in rad, force in N)."""

    t: float
    measured: tuple[float, ...]  # measured motor currents I
    feedforward: tuple[float, ...]  # I_DM of the controller's dynamic model (eq. 2)
    cycle_start: bool  # first sample of a program cycle: the detector's learning marker
    contact: bool  # ground truth: the arm touched the obstacle in this cycle (or a ramp acts)
    contact_force: float  # N, largest total contact force on the arm during the cycle
    q: tuple[float, ...]  # encoder positions
    qd: tuple[float, ...]  # encoder velocities


@dataclass(frozen=True)
class SimResult:
    """Ground truth of a run so far."""

    first_contact_t: float | None  # s, physics time of the first contact
    first_contact_sample: int | None  # index of the sample whose cycle saw it
    stop_requested_t: float | None  # s, when request_stop was called (simulated time)
    stop_t: float | None  # s, when the stop took effect (start of the next cycle)
    stop_reason: str | None
    peak_force: float  # N, largest total contact force of the run
    force_at_stop: float | None  # N, total contact force when the stop took effect
    samples: int

    @property
    def detection_time(self) -> float | None:
        """stop_t − first_contact_t; None without a contact, or for a stop before it."""
        if self.first_contact_t is None or self.stop_t is None:
            return None
        if self.stop_t < self.first_contact_t:
            return None
        return self.stop_t - self.first_contact_t

    @property
    def false_stop(self) -> bool:
        """A stop with no contact before it."""
        return self.stop_t is not None and (
            self.first_contact_t is None or self.stop_t < self.first_contact_t
        )


class ArmState(Enum):
    """Where the arm is in a stop (not the detector's per-joint ``MotionState``)."""

    RUNNING = "running"
    BRAKING = "braking"  # cat 1: controlled ramp to zero velocity
    DRIVES_OFF = "drives_off"  # power removed, brakes not yet engaged
    BRAKED = "braked"


class Simulation:
    """A running cell: plant, controller, program, obstacle. Step it, or iterate ``run``."""

    def __init__(self, config: SimConfig, pacing: Pacing = Pacing.FAST) -> None:
        mj = load_mujoco()
        self._mj = mj
        self.config = config
        self.pacing = pacing
        self.arm: ArmSpec = arm_spec(config.arm)
        arm = self.arm
        n = arm.n_joints
        self._n = n
        self._substeps = config.timing.substeps()
        self._period = config.timing.period
        self._dt = self._period / self._substeps
        payload = config.payload if config.payload is not None else arm.payload
        declared = payload.with_mass_error(config.model_error.payload_error_pct)

        self._plant: Plant = build_plant(
            mj, arm, payload, config.sensing, self._dt, config.obstacle
        )
        self._ctrl_model = build_controller_model(mj, arm, declared, config.model_error)
        self._ctrl_data = mj.MjData(self._ctrl_model)
        kin = Kinematics(mj, self._ctrl_model, "tcp", arm.home)
        self.reference: ReferenceTable = sample_program(config.program, kin, config.timing.rate_hz)

        self.contact_mass: float | None = None  # kg, m_eff the obstacle's contact is tuned to
        if config.obstacle is not None:
            touch = np.asarray(config.obstacle.contact_point)
            row = int(np.argmin(np.linalg.norm(self.reference.tcp - touch, axis=1)))
            normal = np.asarray(config.obstacle.normal, dtype=float)
            arm_mass = contact_mass(mj, self._plant, self.reference.q[row], normal)
            self.contact_mass = calibrate_obstacle(self._plant, config.obstacle, arm_mass)

        drives = arm.drives
        self._k_torque = np.array([d.current_to_joint_torque for d in drives])
        self._i_limit = np.array([d.current_limit for d in drives])
        self._brake = config.stop.brake_torque_factor * self._k_torque * self._i_limit
        friction = [f.scaled(config.effects.friction_scale) for f in arm.friction]
        self._fc_cold = np.array([f.coulomb for f in friction])
        self._fv_cold = np.array([f.viscous for f in friction])
        self._fs_cold = np.array([f.stribeck for f in friction]) * float(config.effects.stribeck)
        self._vs = np.array([f.stribeck_velocity for f in friction])
        self._stribeck = bool(np.any(self._fs_cold > 0.0))
        self._ripple_l = [f.ripple for f in friction]
        self._ripple_cycles_l = [f.ripple_cycles for f in friction]
        self._ripple = any(r > 0.0 for r in self._ripple_l)
        err = config.model_error
        if err.friction is FrictionModel.NONE:
            self._fc_model = np.zeros(n)
            self._fv_model = np.zeros(n)
        else:
            scale = 1.0 + err.friction_error_pct / 100.0
            self._fc_model = self._fc_cold * scale
            self._fv_model = self._fv_cold * scale

        self._idm_table = self._feedforward(self.reference.q, self.reference.qd, self.reference.qdd)
        self._design_gains(config.gains, config.timing.rate_hz)

        self._rng = np.random.default_rng(config.seed)
        self._noise_std = config.sensing.noise_std
        self._quantum = config.sensing.quantum

        # list copies and cached array views for the per-cycle loop
        data, model = self._plant.data, self._plant.model
        self._qpos = data.qpos[:n]
        self._qvel = data.qvel[:n]
        self._act = data.act[:n]
        self._ctrl = data.ctrl[:n]
        self._frictionloss = model.dof_frictionloss[:n]
        self._sensordata = data.sensordata[:4]
        self._n_ref = self.reference.n_samples
        self._ref_q = self.reference.q.tolist()
        self._ref_qd = self.reference.qd.tolist()
        self._ref_idm = self._idm_table.tolist()
        self._zeros = [0.0] * n
        self._kp_l = self._kp.tolist()
        self._kd_l = self._kd.tolist()
        self._ki_t = (self._ki * self._period).tolist()
        self._lim_l = self._i_limit.tolist()
        self._inv_vs = (1.0 / self._vs).tolist()
        self._insert_time = config.obstacle.insert_time if config.obstacle else math.inf

        self._stop_lock = threading.Lock()
        self._stop_request: tuple[float, str] | None = None
        self._reset_state()

    # -- construction helpers -------------------------------------------------------------

    @classmethod
    def from_scenario(
        cls,
        name: str,
        *,
        seed: int = 0,
        rate_hz: float = 1000.0,
        pacing: Pacing = Pacing.FAST,
        **overrides: Any,
    ) -> Simulation:
        """A simulation of a named preset (see ``vcs_edge.sim.scenarios``) with overrides."""
        from vcs_edge.sim.scenarios import build_config

        return cls(build_config(name, seed=seed, rate_hz=rate_hz, **overrides), pacing=pacing)

    def _feedforward(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """I_DM (eq. 2) rows for reference rows: the controller model's inverse dynamics."""
        mj, model, data = self._mj, self._ctrl_model, self._ctrl_data
        out = np.empty_like(q)
        for k in range(q.shape[0]):
            data.qpos[:] = q[k]
            data.qvel[:] = qd[k]
            data.qacc[:] = qdd[k]
            mj.mj_inverse(model, data)
            out[k] = data.qfrc_inverse
        out += self._fc_model * np.tanh(qd / _MODEL_SIGN_VELOCITY) + self._fv_model * qd
        result: np.ndarray = out / self._k_torque
        return result

    def _design_gains(self, gains: FeedbackGains, rate_hz: float) -> None:
        """PID per joint from the controller model's inertia at home: Kp = J·ω², Kd = 2ζJω."""
        mj, model, data = self._mj, self._ctrl_model, self._ctrl_data
        data.qpos[:] = self.arm.home
        data.qvel[:] = 0.0
        mj.mj_forward(model, data)
        full = np.zeros((model.nv, model.nv))
        mj.mj_fullM(model, data, full)
        inertia = np.diag(full)[: self._n]
        omega = 2.0 * math.pi * min(gains.bandwidth_hz, rate_hz / 20.0)
        self._kp = inertia * omega**2 / self._k_torque  # A/rad
        self._kd = 2.0 * gains.damping_ratio * inertia * omega / self._k_torque  # A·s/rad
        self._ki = self._kp * 2.0 * math.pi * gains.integral_hz  # A/(rad·s)

    def _reset_state(self) -> None:
        mj, plant = self._mj, self._plant
        model, data = plant.model, plant.data
        n = self._n
        mj.mj_resetData(model, data)
        q0 = self.reference.q[0]
        data.qpos[:n] = q0
        # The robot has been standing under control before t = 0: drive currents and the PID
        # integrator already hold the true gravity load (no start-up transient).
        mj.mj_kinematics(model, data)
        mj.mj_comPos(model, data)
        gravity = np.zeros(model.nv)
        mj.mj_rne(model, data, 0, gravity)
        holding = gravity[:n] / self._k_torque
        self._integral: list[float] = (holding - self._idm_table[0]).tolist()
        data.act[:n] = holding
        data.ctrl[:n] = holding
        mj.mj_forward(model, data)
        self._k = 0
        self._state = ArmState.RUNNING
        self._state_t = 0.0
        self._brake_q = q0.copy()
        self._brake_qd = np.zeros(n)
        self._brake_ramp = 0.0
        self._next_friction_update = 0.0
        self._fc_now = self._fc_cold.copy()
        self._fc_l = self._fc_now.tolist()
        self._fs_l = self._fs_cold.tolist()
        self._obstacle_in = False
        self._obstacle_pending = self.config.obstacle is not None
        self._noise: list[list[float]] = []
        self._noise_row = 0
        self._first_contact_t: float | None = None
        self._first_contact_sample: int | None = None
        self._stop_requested_t: float | None = None
        self._stop_t: float | None = None
        self._stop_reason: str | None = None
        self._peak_force = 0.0
        self._force_at_stop: float | None = None
        self._last_force = 0.0
        self._wall_start: float | None = None
        self._update_friction(0.0)

    # -- public API -----------------------------------------------------------------------

    @property
    def n_joints(self) -> int:
        return self._n

    @property
    def rate_hz(self) -> float:
        return self.config.timing.rate_hz

    @property
    def period(self) -> float:
        return self._period

    @property
    def cycle_time(self) -> float:
        return self.reference.cycle_time

    @property
    def t(self) -> float:
        """Time of the next sample, on the µs grid: a CAN log of the run (candump keeps µs) then
        carries exactly the simulated times, so its replay decides as the run did."""
        return round(self._k * self._period, 6)

    @property
    def state(self) -> ArmState:
        return self._state

    @property
    def result(self) -> SimResult:
        return SimResult(
            first_contact_t=self._first_contact_t,
            first_contact_sample=self._first_contact_sample,
            stop_requested_t=self._stop_requested_t,
            stop_t=self._stop_t,
            stop_reason=self._stop_reason,
            peak_force=self._peak_force,
            force_at_stop=self._force_at_stop,
            samples=self._k,
        )

    def request_stop(self, reason: str = "api") -> None:
        """Ask the cell to stop (thread-safe). It reacts at the start of the next cycle.

        Only the first request counts; later ones are ignored, as a latched safety stop.
        """
        with self._stop_lock:
            if self._stop_request is None:
                self._stop_request = (self.t, reason)

    def run(self, duration: float) -> Iterator[SimSample]:
        """Samples for ``duration`` seconds from the current time."""
        for _ in range(round(duration * self.rate_hz)):
            yield self.step()

    # -- the loop -------------------------------------------------------------------------
    # The per-cycle code works on Python lists of 6 floats: for vectors this short, list
    # arithmetic is several times cheaper than numpy's per-call overhead.

    def step(self) -> SimSample:
        n = self._n
        k = self._k
        t = round(k * self._period, 6)  # the µs grid of a CAN log's stamps (sample_time)

        if self._stop_request is not None and self._stop_t is None:
            self._apply_stop(t)
        if self._obstacle_pending and t >= self._insert_time:
            self._insert_obstacle()
        if t >= self._next_friction_update:
            self._update_friction(t)

        q = self._qpos.tolist()
        qd = self._qvel.tolist()
        state = self._state
        cycle_start = False
        if state is ArmState.RUNNING:
            row = k % self._n_ref
            q_ref = self._ref_q[row]
            qd_ref = self._ref_qd[row]
            idm = self._ref_idm[row]
            cycle_start = row == 0
        elif state is ArmState.BRAKING:
            ref_q, ref_qd, ref_qdd = self._braking_reference(t)
            q_ref, qd_ref = ref_q.tolist(), ref_qd.tolist()
            idm = self._feedforward(ref_q[None, :], ref_qd[None, :], ref_qdd[None, :])[0].tolist()
            if t - self._state_t >= self._brake_ramp + _CAT1_SETTLE:
                self._state, self._state_t = ArmState.DRIVES_OFF, t
        else:
            idm = self._zeros
            brake_due = t - self._state_t >= self.config.stop.brake_delay
            if state is ArmState.DRIVES_OFF and brake_due:
                self._state, self._state_t = ArmState.BRAKED, t
                self._set_base_friction()

        if state is ArmState.RUNNING or state is ArmState.BRAKING:
            kp, kd, ki_t = self._kp_l, self._kd_l, self._ki_t
            lim, integral = self._lim_l, self._integral
            cmd = []
            for j in range(n):
                err = q_ref[j] - q[j]
                c = idm[j] + kp[j] * err + kd[j] * (qd_ref[j] - qd[j]) + integral[j]
                if -lim[j] < c < lim[j]:  # anti-windup: no integration while clamped
                    integral[j] += ki_t[j] * err
                cmd.append(c)
            self._ctrl[:] = cmd
        else:
            self._ctrl[:] = 0.0

        contact_force = self._integrate(t)

        current = self._act.tolist()
        if self._noise_std > 0.0:
            if self._noise_row >= len(self._noise):
                block = self._rng.standard_normal((_NOISE_BLOCK, n)) * self._noise_std
                self._noise = block.tolist()
                self._noise_row = 0
            noise = self._noise[self._noise_row]
            self._noise_row += 1
            current = [c + w for c, w in zip(current, noise, strict=True)]
        quantum = self._quantum
        if quantum > 0.0:
            current = [round(c / quantum) * quantum for c in current]

        self._k = k + 1
        if self.pacing is Pacing.REALTIME:
            self._pace()
        return SimSample(
            t=t,
            measured=tuple(current),
            feedforward=tuple(idm),
            cycle_start=cycle_start,
            contact=contact_force > 0.0,
            contact_force=contact_force,
            q=tuple(q),
            qd=tuple(qd),
        )

    def _integrate(self, t: float) -> float:
        """Run the physics substeps of one cycle; returns its largest total contact force."""
        mj = self._mj
        model, data = self._plant.model, self._plant.data
        ramp = self.config.force_ramp
        # the dry friction is set per substep when it depends on the speed or the position
        dynamic = (self._stribeck or self._ripple) and self._state is not ArmState.BRAKED
        sense = self._obstacle_in
        force = 0.0
        peak = 0.0  # the cycle's largest force: a short impact between samples still counts
        for s in range(self._substeps):
            t_sub = t + s * self._dt
            if dynamic:
                v = self._qvel.tolist()
                fc, fs, inv_vs = self._fc_l, self._fs_l, self._inv_vs
                loss = [
                    fc[j] + fs[j] * math.exp(-((v[j] * inv_vs[j]) ** 2)) for j in range(self._n)
                ]
                if self._ripple:
                    q = self._qpos.tolist()
                    rip, cyc = self._ripple_l, self._ripple_cycles_l
                    loss = [
                        loss[j] * (1.0 + rip[j] * math.sin(cyc[j] * q[j])) for j in range(self._n)
                    ]
                self._frictionloss[:] = loss
            if ramp is not None:
                self._apply_ramp(ramp, t_sub)
            mj.mj_step(model, data)
            # forces are those of the forward pass at the start of the substep (time t_sub)
            if ramp is not None:
                force = ramp.force(t_sub)
            elif sense:
                found, fx, fy, fz = self._sensordata.tolist()
                force = math.sqrt(fx * fx + fy * fy + fz * fz) if found > 0.0 else 0.0
            if force > peak:
                peak = force
                if self._first_contact_t is None:
                    self._first_contact_t = t_sub
                    self._first_contact_sample = self._k
        self._last_force = force
        if peak > self._peak_force:
            self._peak_force = peak
        return peak

    def _apply_ramp(self, ramp: ForceRamp, t: float) -> None:
        """The ramp's force at the TCP, as a force and moment at the tool body's COM."""
        magnitude = ramp.force(t)
        if magnitude <= 0.0:
            return
        plant = self._plant
        data = plant.data
        f = magnitude * np.asarray(ramp.direction, dtype=float)
        body = plant.tool_body
        lever = data.site_xpos[plant.tcp_site] - data.xipos[body]
        data.xfrc_applied[body, :3] = f
        data.xfrc_applied[body, 3:] = np.cross(lever, f)

    def _insert_obstacle(self) -> None:
        plant = self._plant
        model = plant.model
        geom = plant.obstacle_geom
        model.geom_contype[geom] = OBSTACLE_CONTYPE
        model.geom_conaffinity[geom] = OBSTACLE_CONAFFINITY
        # the broad phase filters on the per-body union of the bits, compiled from the geoms
        body = int(model.geom_bodyid[geom])
        model.body_contype[body] |= OBSTACLE_CONTYPE
        model.body_conaffinity[body] |= OBSTACLE_CONAFFINITY
        if plant.obstacle_body >= 0:
            model.body_gravcomp[plant.obstacle_body] = 0.0
        self._obstacle_in = True
        self._obstacle_pending = False

    def _update_friction(self, t: float) -> None:
        """Thermal drift: the plant's friction at time t (the controller's model stays put)."""
        f_coulomb, f_viscous = self.config.effects.thermal.factors(t)
        self._fc_now = self._fc_cold * f_coulomb
        self._fc_l = self._fc_now.tolist()
        self._fs_l = (self._fs_cold * f_coulomb).tolist()
        self._plant.model.dof_damping[: self._n] = self._fv_cold * f_viscous
        self._set_base_friction()
        self._next_friction_update = t + _FRICTION_UPDATE_PERIOD

    def _set_base_friction(self) -> None:
        """Coulomb friction, plus the brakes' holding torque once they have engaged."""
        loss = self._fc_now
        if self._state is ArmState.BRAKED:
            loss = loss + self._brake
        self._plant.model.dof_frictionloss[: self._n] = loss

    # -- stopping -------------------------------------------------------------------------

    def _apply_stop(self, t: float) -> None:
        with self._stop_lock:
            assert self._stop_request is not None
            requested_t, reason = self._stop_request
        self._stop_requested_t = requested_t
        self._stop_t = t
        self._stop_reason = reason
        self._force_at_stop = self._last_force
        reaction = self.config.stop
        if reaction.ignore:
            return
        if reaction.category is StopCategory.CAT0:
            self._state, self._state_t = ArmState.DRIVES_OFF, t
            return
        row = self._k % self.reference.n_samples
        self._brake_q = self.reference.q[row].copy()
        self._brake_qd = self.reference.qd[row].copy()
        decel = np.asarray(self.arm.max_joint_decel)
        self._brake_ramp = max(reaction.decel_time, float(np.max(np.abs(self._brake_qd) / decel)))
        self._state, self._state_t = ArmState.BRAKING, t

    def _braking_reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cat 1: every joint's reference velocity ramps linearly to zero, synchronised."""
        tau = min(t - self._state_t, self._brake_ramp)
        ramp = self._brake_ramp
        q = self._brake_q + self._brake_qd * (tau - tau * tau / (2.0 * ramp))
        qd = self._brake_qd * (1.0 - tau / ramp)
        qdd = -self._brake_qd / ramp if t - self._state_t < ramp else np.zeros(self._n)
        return q, qd, qdd

    def _pace(self) -> None:
        now = time.monotonic()
        if self._wall_start is None:
            self._wall_start = now - self._period
        delay = self._wall_start + self._k * self._period - now
        if delay > 0:
            time.sleep(delay)
