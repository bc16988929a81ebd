"""Motion programs: time laws, joint and Cartesian moves, cyclic closure."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vcs_edge.errors import ConfigError
from vcs_edge.sim.arms import arm_spec
from vcs_edge.sim.cell import build_controller_model
from vcs_edge.sim.params import SMOOTH_RAMP, ModelError, Profile
from vcs_edge.sim.trajectory import (
    TOOL_DOWN,
    Dwell,
    JointMove,
    Kinematics,
    LinearMove,
    Program,
    TrajectoryError,
    orientation_error,
    profile,
    sample_program,
)


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    arm = arm_spec("ns12")
    model = build_controller_model(mujoco, arm, arm.payload, ModelError.perfect())
    return Kinematics(mujoco, model, "tcp", arm.home)


_MATRIX = arrays(np.float64, (3, 3), elements=st.floats(-1e3, 1e3, allow_subnormal=False))


@given(_MATRIX, _MATRIX)
def test_orientation_error_is_the_sum_of_np_cross_bit_for_bit(mat: np.ndarray, rot: np.ndarray):
    expected = 0.5 * (
        np.cross(mat[:, 0], rot[:, 0])
        + np.cross(mat[:, 1], rot[:, 1])
        + np.cross(mat[:, 2], rot[:, 2])
    )
    assert orientation_error(mat, rot).tobytes() == expected.tobytes()


def test_orientation_error_vanishes_at_the_target_and_not_elsewhere() -> None:
    assert not orientation_error(TOOL_DOWN, TOOL_DOWN).any()
    quarter_z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    # a quarter turn about z from the identity: the error points along z
    np.testing.assert_allclose(orientation_error(np.eye(3), quarter_z), [0.0, 0.0, 1.0])


@pytest.mark.parametrize("kind", list(Profile))
def test_time_laws_go_rest_to_rest_from_0_to_1(kind: Profile) -> None:
    tau = np.linspace(0.0, 2.0, 2001)
    s, sd, sdd = profile(kind, 2.0, tau)
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0)
    assert sd[0] == 0.0 and sd[-1] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(np.gradient(s, tau)[5:-5], sd[5:-5], atol=2e-3)
    if kind is Profile.TRAPEZOID:  # a constant-velocity cruise over the middle half
        middle = (tau > 0.55) & (tau < 1.45)
        np.testing.assert_allclose(sd[middle], sd[1000])
        assert np.all(sdd[middle] == 0.0)


def test_smooth_time_law_is_jerk_limited_with_a_cruise() -> None:
    duration = 4.0
    tau = np.linspace(-0.1, duration + 0.1, 42001)
    _, sd, sdd = profile(Profile.SMOOTH, duration, tau)
    dt = tau[1] - tau[0]
    np.testing.assert_allclose(np.gradient(sd, dt)[2:-2], sdd[2:-2], atol=1e-4)
    # acceleration continuous (starts and ends at zero), jerk bounded by its analytic peak
    assert abs(sdd[0]) == 0.0 and abs(sdd[-1]) == 0.0
    jerk = np.diff(sdd) / dt
    v = 1.0 / (1.0 - SMOOTH_RAMP)
    peak_jerk = 2.0 * np.pi * (2.0 * v / SMOOTH_RAMP) / SMOOTH_RAMP / duration**3
    assert np.abs(jerk).max() <= 1.001 * peak_jerk
    assert np.abs(np.diff(sdd)).max() < 1e-3 * np.abs(sdd).max()  # no acceleration step
    # the acceleration phase lasts SMOOTH_RAMP of the move, then a constant-velocity cruise
    cruise = (tau > SMOOTH_RAMP * duration + 1e-3) & (tau < (1.0 - SMOOTH_RAMP) * duration - 1e-3)
    np.testing.assert_allclose(sd[cruise], v / duration)
    assert np.all(sdd[cruise] == 0.0)
    accel = (tau > 0.0) & (tau < SMOOTH_RAMP * duration)
    assert np.all(sdd[accel] > 0.0)
    # the trapezoid, by contrast, steps its acceleration
    _, _, sdd_trap = profile(Profile.TRAPEZOID, duration, tau)
    assert np.abs(np.diff(sdd_trap)).max() > 0.5 * np.abs(sdd_trap).max()


def test_linear_move_keeps_the_tcp_on_the_line_and_derivatives_consistent(
    kin: Kinematics,
) -> None:
    start, end = (0.85, 0.45, 0.75), (0.85, -0.45, 0.75)
    program = Program("line", start, (LinearMove(end, 1.2), LinearMove(start, 1.2)))
    rate = 500.0
    table = sample_program(program, kin, rate)
    assert table.n_samples == 1200
    for row in range(0, 600, 47):
        pos, rot = kin.tcp_pose(table.q[row])
        assert abs(pos[0] - 0.85) < 1e-9 and abs(pos[2] - 0.75) < 1e-9
        np.testing.assert_allclose(rot, TOOL_DOWN, atol=1e-9)
    dt = 1.0 / rate
    np.testing.assert_allclose(np.gradient(table.q, dt, axis=0)[2:598], table.qd[2:598], atol=4e-3)
    # away from the acceleration steps of the trapezoid, q̈ is the derivative of q̇
    smooth = np.r_[3:147, 153:447, 453:597]
    np.testing.assert_allclose(
        np.gradient(table.qd, dt, axis=0)[smooth], table.qdd[smooth], atol=4e-2
    )


def test_joint_moves_in_both_profiles_and_cartesian_targets(kin: Kinematics) -> None:
    home = tuple(kin.seed)
    other = (0.5, 0.3, 0.0, 0.2, 1.0, -0.4)
    program = Program(
        "joints",
        home,
        (
            JointMove(other, 1.0, Profile.TRAPEZOID),
            Dwell(0.2),
            JointMove((1.0, 0.2, 0.9), 1.0, Profile.QUINTIC),  # to a TCP position
            JointMove(home, 1.0, Profile.QUINTIC),
        ),
    )
    table = sample_program(program, kin, 250.0)
    np.testing.assert_allclose(table.q[250], other, atol=1e-12)
    peak = np.abs(table.qd[:250, 0]).max()
    assert np.sum(np.abs(table.qd[:250, 0]) > 0.999 * peak) > 50  # a trapezoid's plateau
    np.testing.assert_allclose(kin.tcp_pose(table.q[550])[0], (1.0, 0.2, 0.9), atol=2e-3)


def test_programs_must_close_and_stay_reachable(kin: Kinematics) -> None:
    with pytest.raises(ConfigError, match="does not end at its start"):
        sample_program(
            Program("open", (0.85, 0.4, 0.75), (LinearMove((0.85, 0.0, 0.75), 1.0),)), kin, 250.0
        )
    with pytest.raises(TrajectoryError, match="IK does not converge"):
        far = (3.0, 0.0, 0.75)
        sample_program(Program("far", far, (Dwell(1.0),)), kin, 250.0)
