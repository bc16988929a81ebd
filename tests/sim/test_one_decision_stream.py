"""One decision stream: one simulated run replayed three ways gives the same decisions, sample by
sample.

* ``vcs-edge simulate --format candump`` writes the frames the bridge sends;
* CAN-log replay of that log (the daemon's decode → pair → detect path, ``--adapt-at 0``);
* CSV replay of the same samples (the log's decoded values as a table, ``--adapt-at 0``);
* the lock-step demo (simulator, bridge and daemon on the virtual bus, ADAPT_REQ as a command
  frame before the first cycle).

The demo's arm brakes on its stop frame and the simulate run's does not, so the streams are
compared up to the demo's stop. Every field of every Decision is equal (floats exactly): the
simulator's times lie on the µs grid a candump log keeps. The learning ends at 9.0 s in all
three, not at 12.0 s in the CAN-log path (issue 11).
"""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

from vcs_edge.cli import main
from vcs_edge.cli.demo import packaged_config, run_demo
from vcs_edge.config import load_config
from vcs_edge.detector import Decision, Detector
from vcs_edge.pipeline import Step
from vcs_edge.replay.canlog import iter_can_log, replay_can_log
from vcs_edge.replay.tabular import Columns, iter_chunks, open_table, replay_table, resolve

SCENARIO = "paper-left-right-eos"


def _same(a: Decision, b: Decision) -> bool:
    return tuple(a) == tuple(b) or all(
        x == y or (x != x and y != y) for x, y in zip(a, b, strict=True)  # NaN == NaN
    )


@pytest.fixture(scope="module")
def streams(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Decision]]:
    tmp = tmp_path_factory.mktemp("stream")
    log = tmp / "run.log"
    with packaged_config() as config_path:
        config = load_config(config_path)
        assert main(["simulate", "--scenario", SCENARIO, "--format", "candump",
                     "--out", str(log)]) == 0

        can_log: list[Decision] = []
        summary = replay_can_log(log, config, adapt_at=0.0,
                                 on_decision=lambda s: can_log.append(s.decision))

        # the same samples as a table: t, i_k, idm_k, cycle_start (exact decimal floats)
        csv = tmp / "run.csv"
        n = config.n_joints
        lines = ["t," + ",".join(f"i_{j}" for j in range(1, n + 1)) + ","
                 + ",".join(f"idm_{j}" for j in range(1, n + 1)) + ",cycle_start"]
        for step in iter_can_log(log, config):
            s = step.sample
            lines.append(",".join(repr(v) for v in (s.t, *s.measured, *s.feedforward))
                         + f",{int(s.cycle_start)}")
        csv.write_text("\n".join(lines) + "\n")
        header, handle = open_table(str(csv))
        layout = resolve(Columns(), header, str(csv))
        table: list[Decision] = []
        replay_table(str(csv), Detector(n, config.detector), layout,
                     iter_chunks(str(csv), layout, handle), adapt_at=0.0,
                     on_decision=table.append)

        demo: list[Decision] = []

        def record(step: Step) -> None:
            if step.decision is not None:
                demo.append(step.decision)

        outcome = run_demo(config_path, scenario=SCENARIO, out_dir=tmp / "demo",
                           emit=lambda ev: None, on_sample=record)
    assert summary.learning.finished_t == pytest.approx(9.0)
    assert outcome.stop_frame_t is not None
    return {"csv": table, "can_log": can_log, "demo": demo}


def test_csv_and_can_log_replay_decide_the_same_on_every_sample(streams):
    csv, can_log = streams["csv"], streams["can_log"]
    assert len(csv) == len(can_log) == 15000
    diff = [k for k, (a, b) in enumerate(zip(csv, can_log, strict=True)) if not _same(a, b)]
    assert diff == [], f"first difference at {diff[0]}: {csv[diff[0]]} vs {can_log[diff[0]]}"


def test_the_demo_decides_as_the_can_log_replay_up_to_its_stop(streams):
    demo, can_log = streams["demo"], streams["can_log"]
    trip = next(k for k, d in enumerate(demo) if d.any_collision)
    assert 9.9 < demo[trip].t < 10.0  # the box, after the learning
    # up to the trip the arm moved alike; the demo's stop frame, read back after the trip's
    # cycle, brakes it from the next sample on
    common = trip + 1
    diff = [k for k in range(common) if not _same(demo[k], can_log[k])]
    assert diff == [], f"first difference at {diff[0]}: {demo[diff[0]]} vs {can_log[diff[0]]}"
    gen = [d.bias_generation for d in demo[:common]]
    learned = [k for k in range(1, common) if gen[k] != gen[k - 1]]
    assert [demo[k].t for k in learned] == [pytest.approx(9.0)]  # not 12.0
