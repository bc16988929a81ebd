"""The cobot6 preset: a simulated robot with the residue level of a real cobot (generated data)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.baselines.constant import filtered_residue
from bench.sim_calibration import Log, motion_onsets, statistics
from tests.sim.helpers import arrays
from vcs_edge.errors import ConfigError
from vcs_edge.sim import Simulation
from vcs_edge.sim.arms import arm_spec
from vcs_edge.sim.params import Profile
from vcs_edge.sim.scenarios import PTP_CYCLE, build_config, default_duration, random_ptp_program
from vcs_edge.sim.trajectory import JointMove, LinearMove


def _run(rate_hz: float, seconds: float, **overrides: object) -> dict[str, np.ndarray]:
    sim = Simulation.from_scenario("random-ptp", rate_hz=rate_hz, arm="cobot6", **overrides)
    return arrays(list(sim.run(seconds)))


@pytest.fixture(scope="module")
def ptp_100() -> dict[str, np.ndarray]:
    return _run(100.0, default_duration("random-ptp"))


def test_random_program_is_a_closed_joint_program_of_fixed_length_per_seed() -> None:
    arm = arm_spec("cobot6")
    a, b, c = (random_ptp_program(arm, seed) for seed in (0, 0, 1))
    assert a == b and a != c
    for program in (a, c):
        assert program.cycle_time == pytest.approx(PTP_CYCLE)
        assert program.segments[-1].target == pytest.approx(arm.home)
    assert default_duration("random-ptp") == pytest.approx(PTP_CYCLE)


def test_random_ptp_moves_on_the_smooth_law_and_the_paper_presets_keep_the_trapezoid() -> None:
    moves = [
        seg
        for seg in build_config("random-ptp", arm="cobot6").program.segments
        if isinstance(seg, JointMove)
    ]
    assert len(moves) == 6 and all(m.profile is Profile.SMOOTH for m in moves)
    # the real moves last 4.0-6.6 s; the program's random durations are of that order
    assert all(3.5 < m.duration < 6.5 for m in moves)
    trapezoid = build_config("random-ptp", arm="cobot6", profile="trapezoid").program
    assert all(
        seg.profile is Profile.TRAPEZOID for seg in trapezoid.segments if isinstance(seg, JointMove)
    )
    for name in ("paper-left-right-nr", "paper-top-bottom-eos"):
        lines = [
            s
            for s in build_config(name, arm="cobot6").program.segments
            if isinstance(s, LinearMove)
        ]
        assert lines and all(seg.profile is Profile.TRAPEZOID for seg in lines)


def test_random_ptp_reference_and_model_current_have_no_acceleration_step(
    ptp_100: dict[str, np.ndarray],
) -> None:
    sim = Simulation.from_scenario("random-ptp", rate_hz=100.0, arm="cobot6")
    qdd = sim.reference.qdd
    # bounded jerk: per 10 ms the reference acceleration changes by a few % of its peak at most
    step = np.abs(np.diff(qdd, axis=0)).max(axis=0)
    assert np.all(step < 0.05 * np.abs(qdd).max(axis=0))
    # the trapezoid of the same program steps it by its whole peak
    trap = Simulation.from_scenario("random-ptp", rate_hz=100.0, arm="cobot6", profile="trapezoid")
    trap_step = np.abs(np.diff(trap.reference.qdd, axis=0)).max(axis=0)
    assert np.all(trap_step > 0.9 * np.abs(trap.reference.qdd).max(axis=0))
    # so I_DM's inertial part (model inertia off by up to 20 %) has no step either: on the base
    # axis (no gravity) the largest change of I_DM between samples is small against its range
    idm = ptp_100["idm"][:, 0]
    assert np.abs(np.diff(idm)).max() < 0.05 * (idm.max() - idm.min())


def test_random_ptp_at_100_hz_has_the_residue_level_of_the_real_cobot(
    ptp_100: dict[str, np.ndarray],
) -> None:
    a = ptp_100
    assert len(a["t"]) == round(PTP_CYCLE * 100.0)
    assert not a["contact"].any()
    stats = statistics(Log("sim", a["t"], a["i"], a["idm"], a["qd"]))
    std = np.array([s["std"] for s in stats])
    # the real log's residue std is ~1 A on the large joints, ~0.6 A on the wrist (not the
    # few tens of mA of the ns12 preset); the model holds no friction, so R is most of I
    assert np.all(std[:3] > 0.5) and np.all(std[:3] < 2.0)
    assert np.all(std[3:] > 0.3) and np.all(std[3:] < 1.2)
    assert stats[0]["ratio"] > 0.9  # base axis: the model current is nearly nothing
    assert stats[1]["ratio"] < 0.6  # shoulder: gravity, which the model does hold
    # every joint moves and the model misses the friction: R jumps where motion starts
    assert len(motion_onsets(a["t"], a["idm"])) >= 5
    # (smaller than the real 0.4-0.9 A: the sim's joint at rest keeps its last friction and
    # the smooth law starts slowly, see docs/simulator.md; the floor only checks it is there)
    assert all(s["jump"] > 0.1 for s in stats[:3])
    assert all(np.isfinite(s["jump"]) and s["jump"] > 0.05 for s in stats[3:])


def test_residue_jumps_across_a_velocity_reversal_by_about_twice_the_coulomb_friction(
    ptp_100: dict[str, np.ndarray],
) -> None:
    a = ptp_100
    r = filtered_residue(a["t"], a["i"], a["idm"])
    arm = arm_spec("cobot6")
    for j in range(3):
        coulomb_a = arm.friction[j].coulomb / arm.drives[j].current_to_joint_torque
        moving = np.abs(a["qd"][:, j]) > 0.05
        # while it moves, R has the sign of the velocity and at least the Coulomb level
        pos = np.median(r[moving & (a["qd"][:, j] > 0), j])
        neg = np.median(r[moving & (a["qd"][:, j] < 0), j])
        assert pos - neg > 1.5 * coulomb_a


def test_cobot6_runs_at_1_khz_and_is_deterministic_per_seed() -> None:
    one = _run(1000.0, 4.0, seed=3)
    two = _run(1000.0, 4.0, seed=3)
    other = _run(1000.0, 4.0, seed=4)
    assert len(one["t"]) == 4000
    np.testing.assert_array_equal(one["i"], two["i"])
    np.testing.assert_array_equal(one["idm"], two["idm"])
    assert not np.array_equal(one["i"], other["i"])  # the noise differs
    np.testing.assert_array_equal(one["idm"], other["idm"])  # the robot and program do not
    moved = _run(100.0, 4.0, program_seed=5)
    assert not np.array_equal(moved["idm"][-1], _run(100.0, 4.0)["idm"][-1])


def test_cobot6_runs_the_cyclic_paper_scenarios_with_cycle_markers() -> None:
    sim = Simulation.from_scenario(
        "paper-left-right-nr", arm="cobot6", rate_hz=100.0, collision_cycle=1
    )
    a = arrays(list(sim.run(4.2)))
    starts = a["t"][a["cycle_start"]]
    np.testing.assert_allclose(starts, [0.0, 3.0])
    assert sim.result.first_contact_t == pytest.approx(3.9, abs=0.011)
    residue = a["i"] - a["idm"]
    assert np.abs(residue[a["t"] < 3.0, 0]).max() > 0.3  # the friction the model misses


def test_random_ptp_has_no_obstacle() -> None:
    with pytest.raises(ConfigError, match="no collision fixture"):
        Simulation.from_scenario("random-ptp", arm="cobot6", force_ramp=True)
