"""Physics sanity: gravity currents, an ideal model's residue, J^T·F on the joints, drift."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tests.sim.conftest import IDEAL
from tests.sim.helpers import arrays, hold
from vcs_edge.sim import Simulation
from vcs_edge.sim.arms import arm_spec
from vcs_edge.sim.collision import ForceRamp
from vcs_edge.sim.dh import NS12


def _gravity_torques_by_hand(q: np.ndarray) -> np.ndarray:
    """τ_g of the NS-12 from the DH table alone: Σ over outboard links of (c − p_j) × m·g · z_j."""
    links = NS12.links
    frames = [np.eye(4)]
    frames[0][2, 3] = NS12.base_height
    for link, qi in zip(links, q, strict=True):
        th = qi + link.theta_offset
        ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(link.alpha), math.sin(link.alpha)
        step = np.array(
            [
                [ct, -st * ca, st * sa, link.a * ct],
                [st, ct * ca, -ct * sa, link.a * st],
                [0.0, sa, ca, link.d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        frames.append(frames[-1] @ step)
    weight = np.array([0.0, 0.0, -9.81])
    coms = [frames[i + 1] @ np.array([*link.com, 1.0]) for i, link in enumerate(links)]
    tau = np.zeros(len(links))
    for j in range(len(links)):
        axis, origin = frames[j][:3, 2], frames[j][:3, 3]
        for i in range(j, len(links)):
            tau[j] += np.cross(coms[i][:3] - origin, links[i].mass * weight) @ axis
    # the motors hold the load: τ_motor = −τ_g
    result: np.ndarray = -tau
    return result


def test_static_pose_gravity_currents_match_a_hand_calculation() -> None:
    arm = arm_spec("ns12")
    q = np.array([0.4, 0.5, -0.3, 0.7, 0.9, 0.2])
    sim = hold(tuple(q), 1.0, payload_mass=0.0, **IDEAL)
    samples = arrays(list(sim.run(1.0)))
    k_torque = np.array([d.current_to_joint_torque for d in arm.drives])
    expected = _gravity_torques_by_hand(q) / k_torque
    measured = samples["i"][-50:].mean(axis=0)
    assert np.abs(expected[1]) > 1.0  # the shoulder carries amperes: a meaningful check
    np.testing.assert_allclose(measured, expected, atol=2e-3)
    # and the feedforward of a perfect model agrees with it
    np.testing.assert_allclose(samples["idm"][-1], expected, atol=2e-3)


def test_static_gravity_matches_mj_rne_on_the_raw_model() -> None:
    arm = arm_spec("puma560")
    q = np.array(arm.home)
    model = mujoco.MjModel.from_xml_path(str(arm.xml_path))
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    rne = np.zeros(model.nv)
    mujoco.mj_rne(model, data, 0, rne)
    k_torque = np.array([d.current_to_joint_torque for d in arm.drives])
    sim = hold(tuple(q), 1.0, arm="puma560", payload_mass=0.0, **IDEAL)
    measured = arrays(list(sim.run(1.0)))["i"][-50:].mean(axis=0)
    np.testing.assert_allclose(measured, rne / k_torque, atol=2e-3)


def _residue(samples: list) -> np.ndarray:
    a = arrays(samples)
    result: np.ndarray = a["i"] - a["idm"]
    return result


def test_perfect_model_without_noise_gives_a_near_zero_residue() -> None:
    ideal = Simulation.from_scenario("paper-left-right-nr", collision=False, **IDEAL)
    r_ideal = _residue(list(ideal.run(ideal.cycle_time)))
    realistic = Simulation.from_scenario(
        "paper-left-right-nr", collision=False, noise_std=0.0, quantum=0.0
    )
    r_real = _residue(list(realistic.run(realistic.cycle_time)))
    rms_ideal = np.sqrt(np.mean(r_ideal**2, axis=0))
    rms_real = np.sqrt(np.mean(r_real**2, axis=0))
    # ≈ 0: a few tens of mA rms (current-loop lag at acceleration steps, stiction at start)
    assert np.all(rms_ideal < 0.03), rms_ideal
    assert np.all(np.percentile(np.abs(r_ideal), 90, axis=0) < 0.05)
    # the imperfect model is what makes the residue: clearly larger on the main axes
    assert np.all(rms_real[:3] > 2.0 * rms_ideal[:3]), (rms_real, rms_ideal)


@pytest.mark.parametrize(
    ("direction", "loaded", "free"),
    [
        # a vertical push under the wrist centre: only the shoulder and the elbow carry it
        ((0.0, 0.0, 1.0), (1, 2), (0, 3, 4, 5)),
        # a sideways push: base and forearm roll carry it; the wrist bend and flange do not
        ((0.0, 1.0, 0.0), (0, 3), (4, 5)),
    ],
)
def test_flange_force_shows_on_the_joints_whose_jacobian_carries_it(
    direction: tuple[float, float, float], loaded: tuple[int, ...], free: tuple[int, ...]
) -> None:
    arm = arm_spec("ns12")
    q = np.array(arm.home)
    force = 150.0
    ramp = ForceRamp(start_time=0.5, rate=10_000.0, max_force=force, direction=direction)
    # frictionless plant: stiction could otherwise absorb part of the load with no motion
    sim = hold(tuple(q), 3.0, ramp=ramp, plant_friction_scale=0.0, **IDEAL)
    a = arrays(list(sim.run(3.0)))
    before = a["i"][(a["t"] > 0.3) & (a["t"] < 0.5)].mean(axis=0)
    after = a["i"][a["t"] > 2.5].mean(axis=0)

    model = mujoco.MjModel.from_xml_path(str(arm.xml_path))
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    jacp = np.zeros((3, model.nv))
    site = model.site("flange")
    tcp = data.site_xpos[site.id] + data.site_xmat[site.id].reshape(3, 3)[:, 2] * arm.tool_length
    mujoco.mj_jac(model, data, jacp, None, tcp, model.site_bodyid[site.id])
    tau_ext = jacp.T @ (force * np.array(direction))
    k_torque = np.array([d.current_to_joint_torque for d in arm.drives])
    expected = -tau_ext / k_torque  # the motors balance the external torque
    change = after - before
    for j in loaded:
        assert abs(expected[j]) > 0.05
        assert change[j] == pytest.approx(expected[j], rel=0.03, abs=0.005)
    for j in free:
        assert abs(change[j]) < 0.005


def _cycles(sim: Simulation, cycles: int) -> np.ndarray:
    """Residues as (cycle, sample within the cycle, joint)."""
    r = _residue(list(sim.run(cycles * sim.cycle_time)))
    return r.reshape(cycles, -1, r.shape[1])


def test_thermal_drift_changes_the_residue_slowly_and_only_slowly() -> None:
    quiet = {"noise_std": 0.0, "quantum": 0.0}
    cold = _cycles(Simulation.from_scenario("soak", rate_hz=250.0, **quiet), 3)
    warm = _cycles(Simulation.from_scenario("soak", rate_hz=250.0, warm_start=7200.0, **quiet), 1)
    steady = _cycles(Simulation.from_scenario("soak", rate_hz=250.0, drift=False, **quiet), 3)

    # a warm robot (friction down) shows a residue shifted by a good fraction of an ampere
    shift = np.abs(warm[0] - cold[0]).max(axis=0)
    assert shift[:3].max() > 0.05, shift
    # ...but from one 3 s cycle to the next (τ = 20 min) it changes by a tiny fraction of that
    step = np.abs(cold[2] - cold[1]).max(axis=0)
    assert np.all(step[:3] < 0.03 * shift[:3] + 2e-3), (step, shift)
    # without drift the cycles repeat
    assert np.abs(steady[2] - steady[1]).max() < 2e-3
