"""Presets, collision ground truth, control rates, stop reaction, overrides."""

from __future__ import annotations

import numpy as np
import pytest

from tests.sim.helpers import arrays
from vcs_edge.errors import ConfigError
from vcs_edge.sim import SCENARIOS, ArmState, Simulation, build_config
from vcs_edge.sim.scenarios import Fixture, default_duration, planned_contact, scenario

# random-ptp has no short repeating cycle: tests/sim/test_sim_cobot6.py covers it
CYCLIC = sorted(name for name in SCENARIOS if name != "random-ptp")


@pytest.mark.parametrize("name", CYCLIC)
def test_every_preset_runs_and_collision_presets_hit_after_three_free_cycles(name: str) -> None:
    sim = Simulation.from_scenario(name, rate_hz=100.0)
    sc = scenario(name)
    cycle = sim.cycle_time
    assert 2.0 <= cycle <= 5.0
    planned = planned_contact(name)
    run_for = planned + 0.2 if planned is not None else cycle * 2
    a = arrays(list(sim.run(run_for)))
    starts = a["t"][a["cycle_start"]]
    np.testing.assert_allclose(np.diff(starts), cycle)
    assert starts[0] == 0.0
    if sc.fixture is Fixture.NONE:
        assert not a["contact"].any()
        assert sim.result.first_contact_t is None
        return
    first = sim.result.first_contact_t
    assert first is not None
    assert first >= 3 * cycle  # three collision-free learning cycles first, as in the paper
    assert first == pytest.approx(planned, abs=0.005)
    k = sim.result.first_contact_sample
    assert k is not None
    assert not a["contact"][:k].any() and a["contact"][k]
    assert a["force"][k] > 0.0 and np.all(a["force"][:k] == 0.0)


def _until_contact(sim: Simulation, extra: float) -> dict[str, np.ndarray]:
    return arrays(list(sim.run(0.9 + extra)))


@pytest.mark.parametrize("rate", [1000.0, 500.0, 250.0, 100.0])
def test_every_control_rate_runs_with_the_same_contact_physics(rate: float) -> None:
    sim = Simulation.from_scenario("paper-left-right-eos", rate_hz=rate, collision_cycle=0)
    a = _until_contact(sim, 0.1)
    assert len(a["t"]) == round(1.0 * rate)
    np.testing.assert_allclose(np.diff(a["t"]), 1.0 / rate)
    residue = a["i"] - a["idm"]
    free = a["t"] < 0.85
    assert np.abs(residue[free]).max() < 0.6  # tenths of an ampere without a collision
    assert sim.result.first_contact_t == pytest.approx(0.9, abs=0.002)
    # 50 ms into the cardboard the base axis residue is well above its collision-free level
    late = a["t"] > sim.result.first_contact_t + 0.05
    assert np.abs(residue[late, 0]).max() > 3 * np.abs(residue[free, 0]).max()


def test_lighter_variant_arm_runs_the_paper_scenarios() -> None:
    sim = Simulation.from_scenario(
        "paper-top-bottom-nr", arm="puma560", rate_hz=250.0, collision_cycle=0
    )
    a = _until_contact(sim, 0.1)
    assert sim.n_joints == 6
    assert 0.5 < np.abs(a["i"][:, 1]).max() < 10.0  # the PUMA's shoulder: about an ampere
    assert sim.result.first_contact_t == pytest.approx(0.9, abs=0.002)


def test_same_seed_gives_identical_samples_and_another_seed_other_noise() -> None:
    def run(seed: int) -> list:
        sim = Simulation.from_scenario(
            "paper-left-right-nr", seed=seed, rate_hz=250.0, collision_cycle=0
        )
        return list(sim.run(1.2))

    a, b, c = run(3), run(3), run(4)
    assert a == b
    assert [s.measured for s in a] != [s.measured for s in c]
    # the noise seed leaves the model alone
    assert [s.feedforward for s in a] == [s.feedforward for s in c]


def _contact_then_stop(after: float, **overrides: object) -> tuple[Simulation, dict]:
    sim = Simulation.from_scenario(
        "paper-left-right-nr", rate_hz=500.0, collision_cycle=0, **overrides
    )
    samples = []
    while sim.result.first_contact_t is None or sim.t < sim.result.first_contact_t + after:
        samples.append(sim.step())
    sim.request_stop("test")
    samples += list(sim.run(0.6))
    return sim, arrays(samples)


def test_category_0_stop_cuts_the_drives_and_brakes_and_records_detection_time() -> None:
    sim, a = _contact_then_stop(0.02)
    r = sim.result
    assert r.stop_reason == "test"
    assert r.stop_t == pytest.approx(r.stop_requested_t)
    assert r.detection_time == pytest.approx(r.stop_t - r.first_contact_t)
    assert 0.019 <= r.detection_time <= 0.023
    assert r.force_at_stop is not None and r.force_at_stop > 0.0
    assert sim.state is ArmState.BRAKED
    after = a["t"] >= r.stop_t
    assert np.all(a["idm"][after] == 0.0)
    assert np.abs(a["qd"][a["t"] > r.stop_t + 0.3]).max() < 0.01  # standing on its brakes
    assert not a["cycle_start"][after].any()


def test_category_1_stop_decelerates_under_control_then_brakes() -> None:
    sim, a = _contact_then_stop(0.02, stop_category=1)
    r = sim.result
    after = a["t"] >= r.stop_t
    speed = np.abs(a["qd"][after, 0])
    assert speed[0] > 0.3  # still moving when the stop starts...
    assert speed[-1] < 0.01  # ...and standing at the end
    assert np.any(a["idm"][after][:50] != 0.0)  # the drives stay on for the ramp
    assert sim.state is ArmState.BRAKED


def test_ignored_stop_is_recorded_but_the_robot_keeps_going() -> None:
    sim, a = _contact_then_stop(0.02, ignore_stop=True)
    r = sim.result
    assert r.stop_t is not None and r.detection_time is not None
    assert sim.state is ArmState.RUNNING
    assert np.abs(a["qd"][a["t"] > r.stop_t + 0.1, 0]).max() > 0.3  # still moving


def test_a_stop_before_any_contact_is_a_false_stop() -> None:
    sim = Simulation.from_scenario("paper-left-right-nr", rate_hz=250.0)
    list(sim.run(0.5))
    sim.request_stop("detector")
    sim.request_stop("later request, ignored")
    list(sim.run(0.1))
    assert sim.result.false_stop
    assert sim.result.detection_time is None
    assert sim.result.stop_reason == "detector"


def test_force_ramp_grows_at_its_rate_from_mid_stroke() -> None:
    sim = Simulation.from_scenario(
        "force-ramp", rate_hz=250.0, collision_cycle=0, force_ramp_rate=100.0
    )
    a = arrays(list(sim.run(1.4)))
    assert sim.result.first_contact_t == pytest.approx(0.9, abs=0.005)
    k = int(np.argmax(a["t"] >= 1.3))
    assert a["force"][k] == pytest.approx(100.0 * (a["t"][k] - 0.9), abs=1.0)


def test_payload_error_shifts_the_feedforward_not_the_measurement() -> None:
    common = {"rate_hz": 250.0, "collision": False, "noise_std": 0.0}
    exact = arrays(list(Simulation.from_scenario("paper-left-right-nr", **common).run(1.0)))
    wrong = arrays(list(Simulation.from_scenario("payload-error-large", **common).run(1.0)))
    np.testing.assert_allclose(exact["i"], wrong["i"], atol=0.25)  # same robot, same motion
    # the undeclared 8 kg payload is missing from the shoulder's feedforward at rest
    assert abs(exact["idm"][0, 1] - wrong["idm"][0, 1]) > 0.2


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"material": "steel wool"}, "material"),
        ({"position": "middle"}, "position"),
        ({"no_such_override": 1}, "no_such_override"),
        ({"collision": "maybe"}, "collision"),
        ({"stop_category": 2}, "stop_category"),
        ({"rate_hz": 333.0}, "333"),
    ],
)
def test_bad_overrides_give_a_clear_one_line_config_error(kwargs: dict, key: str) -> None:
    rate = kwargs.pop("rate_hz", 1000.0)
    with pytest.raises(ConfigError) as info:
        build_config("paper-left-right-eos", rate_hz=rate, **kwargs)
    message = str(info.value)
    assert key in message and "\n" not in message


def test_unknown_scenario_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown scenario"):
        Simulation.from_scenario("paper-left-right-mars")


def test_default_durations_give_a_short_demo_and_a_long_soak() -> None:
    assert default_duration("paper-left-right-eos") == pytest.approx(15.0)
    assert default_duration("soak") >= 1800.0


def test_realtime_pacing_never_runs_ahead_of_the_wall_clock() -> None:
    import time

    from vcs_edge.sim import Pacing

    sim = Simulation.from_scenario("paper-left-right-nr", rate_hz=100.0, pacing=Pacing.REALTIME)
    start = time.monotonic()
    list(sim.run(0.2))
    assert time.monotonic() - start >= 0.19  # a lower bound only: slow machines still pass


def test_a_stop_requested_from_another_thread_takes_effect_at_the_next_cycle() -> None:
    import threading

    sim = Simulation.from_scenario("paper-left-right-nr", rate_hz=250.0)
    list(sim.run(0.4))
    worker = threading.Thread(target=sim.request_stop, args=("bus stop frame",))
    worker.start()
    worker.join()
    t_request = sim.t
    sim.step()
    assert sim.result.stop_t == pytest.approx(t_request)
    assert sim.result.stop_reason == "bus stop frame"
    assert sim.state is ArmState.DRIVES_OFF


def test_overrides_take_command_line_words_and_check_their_range() -> None:
    from vcs_edge.sim.params import Profile
    from vcs_edge.sim.scenarios import OVERRIDES

    assert OVERRIDES["collision"][1]("collision", "yes") is True
    assert OVERRIDES["profile"][1]("profile", "QUINTIC") is Profile.QUINTIC
    assert OVERRIDES["collision_cycle"][1]("collision_cycle", "2") == 2
    for key, value in (("collision_cycle", -1), ("noise_std", "-0.1"), ("stop_category", 2)):
        with pytest.raises(ConfigError) as info:
            build_config("paper-left-right-eos", **{key: value})
        assert info.value.key == key and "expected" in info.value.message
