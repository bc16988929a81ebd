"""Builds the two MuJoCo models of a run from the shipped arm MJCF.

* The **plant**: the true arm with its drives (a first-order current filter per joint, so the
  actuator's activation *is* the motor current), rotor inertias, true friction, the actual
  payload, the floor, and the obstacle on its pedestal.
* The **controller's model**: the same kinematics with perturbed link masses and inertias and
  the declared payload, no friction and no cell; it only feeds ``mj_inverse`` for I_DM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from vcs_edge.sim.arms import ArmSpec
from vcs_edge.sim.collision import Obstacle
from vcs_edge.sim.params import CurrentSensing, ModelError, Payload

# Contact filter bits: links touch the obstacle only; the obstacle touches links and supports.
_ARM_BIT, _OBSTACLE_BIT, _SUPPORT_BIT = 1, 2, 4
# floor and pedestal are steel: hard contacts, so a squeezed box's compliance is its own
_SUPPORT_SOLREF = [0.004, 1.0]
_SUPPORT_SOLIMP = [0.95, 0.99, 0.001, 0.5, 2.0]
RIGID_TIMECONST = 0.004  # s: ≥ 2 physics steps at 1 kHz, as MuJoCo requires
TCP_SITE = "tcp"
TOOL_BODY = "tool"
OBSTACLE = "obstacle"
CONTACT_SENSOR = "obstacle_contact"  # sensordata: [matched contacts, fx, fy, fz]


def _add_tool(mj: ModuleType, spec: Any, arm: ArmSpec, payload: Payload) -> None:
    """The tool body on the flange: carries the payload's inertia, the tool geom and the TCP."""
    flange = spec.site("flange")
    tool = spec.body("link6").add_body(name=TOOL_BODY, pos=flange.pos, quat=flange.quat)
    tool.explicitinertial = True
    tool.mass = max(payload.mass, 1e-6)
    tool.ipos = list(payload.com)
    tool.inertia = [max(v, 1e-7) for v in payload.inertia]
    tool.add_geom(
        name="tool",
        type=mj.mjtGeom.mjGEOM_CYLINDER,
        fromto=[0.0, 0.0, 0.0, 0.0, 0.0, arm.tool_length],
        size=[arm.tool_radius, 0.0, 0.0],
        rgba=[0.2, 0.2, 0.25, 1.0],
    )
    tool.add_site(name=TCP_SITE, pos=[0.0, 0.0, arm.tool_length], size=[0.01, 0.0, 0.0])


@dataclass
class Plant:
    """The compiled plant and the indices the simulation loop needs."""

    model: Any
    data: Any
    arm_geoms: np.ndarray  # geom ids of the links and the tool
    obstacle_geom: int  # -1 when there is no obstacle
    obstacle_body: int  # -1 when there is no obstacle or it is fixed
    obstacle_qpos: int  # qpos address of the obstacle's free joint (-1 if none)
    tool_body: int
    tcp_site: int


def build_plant(
    mj: ModuleType,
    arm: ArmSpec,
    payload: Payload,
    sensing: CurrentSensing,
    physics_dt: float,
    obstacle: Obstacle | None,
) -> Plant:
    spec = mj.MjSpec.from_file(str(arm.xml_path))
    spec.option.timestep = physics_dt
    spec.option.integrator = mj.mjtIntegrator.mjINT_EULER  # implicit in the joint damping
    # a box at rest sleeps (no contact rows to solve) until the arm touches it: ~2× faster
    spec.option.enableflags |= int(mj.mjtEnableBit.mjENBL_SLEEP)
    # exact constraint-space inertia and elliptic cones: the contact's normal spring then acts
    # as set (one normal row per contact point), see calibrate_obstacle
    spec.option.enableflags |= int(mj.mjtEnableBit.mjENBL_DIAGEXACT)
    spec.option.cone = mj.mjtCone.mjCONE_ELLIPTIC
    _add_tool(mj, spec, arm, payload)
    tau = 1.0 / (2.0 * math.pi * sensing.bandwidth_hz)
    for i, (drive, friction) in enumerate(zip(arm.drives, arm.friction, strict=True), start=1):
        joint = spec.joint(f"j{i}")
        joint.armature = drive.reflected_inertia
        joint.damping = [friction.viscous, 0.0, 0.0]
        joint.frictionloss = friction.coulomb
        # the stiffest friction constraint MuJoCo allows at this step: no creep under a brake
        joint.solref_friction = [2.0 * physics_dt, 1.0]
        spec.add_actuator(
            name=f"m{i}",
            target=f"j{i}",
            trntype=mj.mjtTrn.mjTRN_JOINT,
            dyntype=mj.mjtDyn.mjDYN_FILTEREXACT,  # activation = actual current, lag τ
            dynprm=[tau] + [0.0] * 9,
            gaintype=mj.mjtGain.mjGAIN_FIXED,
            gainprm=[1.0] + [0.0] * 9,
            biastype=mj.mjtBias.mjBIAS_NONE,
            gear=[drive.current_to_joint_torque, 0.0, 0.0, 0.0, 0.0, 0.0],
            ctrllimited=mj.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=[-drive.current_limit, drive.current_limit],
        )
    world = spec.worldbody
    world.add_geom(
        name="floor",
        type=mj.mjtGeom.mjGEOM_PLANE,
        size=[6.0, 6.0, 0.1],
        contype=_SUPPORT_BIT,
        conaffinity=_OBSTACLE_BIT,
        priority=2,
        solref=_SUPPORT_SOLREF,
        solimp=_SUPPORT_SOLIMP,
        rgba=[0.8, 0.8, 0.8, 1.0],
    )
    if obstacle is not None:
        _add_obstacle(mj, world, obstacle)
        # net force between the arm's subtree (links and tool) and the box, computed in C
        spec.add_sensor(
            name=CONTACT_SENSOR,
            type=mj.mjtSensor.mjSENS_CONTACT,
            objtype=mj.mjtObj.mjOBJ_XBODY,
            objname="link1",
            reftype=mj.mjtObj.mjOBJ_GEOM,
            refname=OBSTACLE,
            intprm=[3, 3, 1],  # data = found|force, reduce = netforce, one slot
        )
    model = spec.compile()
    data = mj.MjData(model)
    arm_bodies = {model.body(f"link{i}").id for i in range(1, arm.n_joints + 1)}
    tool_body = model.body(TOOL_BODY).id
    arm_bodies.add(tool_body)
    arm_geoms = np.array(
        [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in arm_bodies], dtype=np.int64
    )
    obstacle_geom = obstacle_body = obstacle_qpos = -1
    if obstacle is not None:
        obstacle_geom = model.geom(OBSTACLE).id
        if obstacle.box_mass is not None:
            obstacle_body = model.body(OBSTACLE).id
            obstacle_qpos = int(model.jnt_qposadr[model.body_jntadr[obstacle_body]])
    return Plant(
        model=model,
        data=data,
        arm_geoms=arm_geoms,
        obstacle_geom=obstacle_geom,
        obstacle_body=obstacle_body,
        obstacle_qpos=obstacle_qpos,
        tool_body=tool_body,
        tcp_site=model.site(TCP_SITE).id,
    )


def _add_obstacle(mj: ModuleType, world: Any, obstacle: Obstacle) -> None:
    params = obstacle.params
    half = [s / 2.0 for s in obstacle.size]
    cx, cy, cz = obstacle.center
    bottom = cz - half[2]
    if bottom > 1e-3:  # a pedestal carries the box up into the path
        world.add_geom(
            name="pedestal",
            type=mj.mjtGeom.mjGEOM_BOX,
            size=[half[0] * 1.2, half[1] * 1.2, bottom / 2.0],
            pos=[cx, cy, bottom / 2.0],
            contype=_SUPPORT_BIT,
            conaffinity=_OBSTACLE_BIT,
            priority=2,
            friction=[params.friction, 0.005, 0.0001],
            solref=_SUPPORT_SOLREF,
            solimp=_SUPPORT_SOLIMP,
            rgba=[0.4, 0.4, 0.45, 1.0],
        )
    geom_args = dict(
        name=OBSTACLE,
        type=mj.mjtGeom.mjGEOM_BOX,
        size=half,
        contype=0,  # enabled when the obstacle is inserted
        conaffinity=0,
        priority=1,  # its material sets the arm-box contact; the supports set box-support
        friction=[params.friction, 0.005, 0.0001],
        solref=[-1.0, -1.0],  # direct format, set by calibrate_obstacle once m_eff is known
        solimp=[*params.solimp, 0.5, 2.0],
        rgba=[0.75, 0.6, 0.4, 1.0],
    )
    mass = obstacle.box_mass
    if mass is None:
        # fixed to the cell: a mocap body (world geoms enabled at run time never collide)
        world.add_body(name=OBSTACLE, pos=[cx, cy, cz], mocap=True).add_geom(**geom_args)
        return
    body = world.add_body(name=OBSTACLE, pos=[cx, cy, cz])
    body.gravcomp = 1.0  # floats, contact-free, until inserted
    body.add_freejoint()
    body.add_geom(mass=mass, **geom_args)


OBSTACLE_CONTYPE = _OBSTACLE_BIT
OBSTACLE_CONAFFINITY = _ARM_BIT | _SUPPORT_BIT


def link_errors(error: ModelError, n_links: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-link (mass, inertia) multipliers of the controller's model, drawn from error.seed."""
    rng = np.random.default_rng(error.seed)
    mass = 1.0 + rng.uniform(-1.0, 1.0, n_links) * error.link_mass_pct / 100.0
    inertia = 1.0 + rng.uniform(-1.0, 1.0, n_links) * error.link_inertia_pct / 100.0
    return mass, inertia


def build_controller_model(
    mj: ModuleType, arm: ArmSpec, declared_payload: Payload, error: ModelError
) -> Any:
    spec = mj.MjSpec.from_file(str(arm.xml_path))
    _add_tool(mj, spec, arm, declared_payload)
    mass_f, inertia_f = link_errors(error, arm.n_joints)
    for i, drive in enumerate(arm.drives, start=1):
        body = spec.body(f"link{i}")
        body.mass = body.mass * float(mass_f[i - 1])
        body.inertia = [v * float(inertia_f[i - 1]) for v in body.inertia]
        spec.joint(f"j{i}").armature = drive.reflected_inertia  # motor datasheet: known
    return spec.compile()


def contact_mass(mj: ModuleType, plant: Plant, q: np.ndarray, normal: np.ndarray) -> float:
    """Effective mass (kg) of the arm at the TCP along ``normal``, in configuration ``q``."""
    model = plant.model
    data = mj.MjData(model)
    n = q.size
    data.qpos[:n] = q
    mj.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mj.mj_fullM(model, data, full)
    jacp = np.zeros((3, model.nv))
    mj.mj_jacSite(model, data, jacp, None, plant.tcp_site)
    jn = normal @ jacp[:, :n]
    return float(1.0 / (jn @ np.linalg.solve(full[:n, :n], jn)))


def calibrate_obstacle(plant: Plant, obstacle: Obstacle, arm_mass: float) -> float:
    """Set the box's direct-format solref from its N/m figures; returns the m_eff used (kg)."""
    params = obstacle.params
    if params.stiffness is None:  # hard contact: MuJoCo's (time constant, damping ratio) form
        plant.model.geom_solref[plant.obstacle_geom] = (RIGID_TIMECONST, params.damping_ratio)
        return arm_mass
    m_eff = arm_mass
    box = obstacle.box_mass
    if box is not None:
        # MuJoCo's constraint-space inertia of the contact row holds both bodies, in series,
        # whether or not a support stops the box
        m_eff = 1.0 / (1.0 / arm_mass + 1.0 / box)
    # the stiffness is shared by the contact points MuJoCo generates for the planned touch
    stiffness = params.stiffness / obstacle.contact_points
    damping = 2.0 * params.damping_ratio * math.sqrt(stiffness * m_eff)
    plant.model.geom_solref[plant.obstacle_geom] = (-stiffness / m_eff, -damping / m_eff)
    return m_eff
