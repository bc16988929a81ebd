"""HIL: ``kill -9`` of the daemon at random moments, then a restart (issue 5, test 4).

The daemon learns a sensitivity (ADAPT_REQ with cansend, one work cycle), then runs on while
the robot keeps working: the sensitivity adapts every cycle and the state file is saved every
0.2 s, so kills land before, during and after writes. After every SIGKILL the state directory
holds a valid state file (JSON, the config's hash, the learned bias generation), nothing is
moved aside as corrupt, and the restarted daemon reports the learned bias generation in its
first status frame, before the robot's next sample. 5 kills in CI; the long variant 100.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import time
from typing import Any

import pytest

from . import daemon_rig as r

pytestmark = pytest.mark.hil

SAVE_INTERVAL_S = 0.2


def check_state_dir(state_dir: Any, config_hash: str, generation: int) -> dict[str, Any]:
    names = sorted(p.name for p in state_dir.iterdir())
    assert not [n for n in names if n.endswith((".corrupt", ".stale"))], names
    doc = json.loads((state_dir / "profile-0.json").read_text())  # never a torn file
    assert doc["config_hash"] == config_hash and doc["profile"] == 0, doc
    assert doc["state"]["bias_generation"] == generation, doc["state"]
    assert not doc["state"]["learning_interrupted"]
    return doc


@pytest.mark.parametrize(
    "kills",
    [pytest.param(5, id="5-kills"), pytest.param(100, id="100-kills", marks=pytest.mark.long)],
)
@pytest.mark.timeout_s(360)
def test_kill9_at_random_moments_restores_the_learned_state(rig: r.Rig, kills: int) -> None:
    from vcs_edge.frames import CommandCode, CommandResult, DaemonState

    if kills > 5:
        rig.limit = None  # the long variant: many daemon starts
    seed = int(os.environ.get("VCS_EDGE_HIL_SEED", str(random.SystemRandom().randrange(10**6))))
    rng = random.Random(seed)
    print(f"\nkill moments: seed {seed} (VCS_EDGE_HIL_SEED={seed} repeats them)")
    cfg = rig.config(
        {"detector": {"learning_cycles": 1}, "state": {"save_interval_s": SAVE_INTERVAL_S}}
    )
    state_dir = cfg.parent / "state"
    config_hash = r.load_config(cfg).config_hash
    obs = rig.observer(clock_id=None)  # no robot time needed: spare the guest's CPU
    daemon, _ = rig.start_daemon(cfg, obs, name="daemon-0")
    rig.cansend(rig.command(CommandCode.ADAPT_REQ, counter=1))
    obs.wait_status(lambda s: s.last_command_result is CommandResult.ACCEPTED, 60)
    # the robot works for the whole test (collision-free cycles, canplayer loops for ever)
    log = rig.player_log(r.cyclic_run(), unarmed_after=0)
    since = time.time()
    rig.play(log, loops="i")
    _, learned = obs.wait_status(lambda s: s.bias_generation >= 1, 120, since=since)
    generation = learned.bias_generation
    assert generation == 1
    r.wait_until(
        lambda: (d := r.state_doc(state_dir)) and d["state"]["bias_generation"] == generation,
        60,
        "the learned state file",
    )
    saved_at, restart_s = [], []
    for i in range(1, kills + 1):
        # a random moment: up to 1 s of running (several periodic saves) after the restart
        time.sleep(rng.uniform(0.0, 1.0))
        assert daemon.kill9() == -9
        saved_at.append(check_state_dir(state_dir, config_hash, generation)["saved_at"])
        since = time.time()
        daemon, status = rig.start_daemon(cfg, obs, name=f"daemon-{i}")
        restart_s.append(time.time() - since)
        # the first status of the new process, sent before any sample was handled: restored
        assert status.bias_generation == generation, (i, status)
        assert status.state in (DaemonState.IDLE, DaemonState.MONITORING), status
        _, status = obs.wait_status(lambda s: s.state is DaemonState.MONITORING, 60, since=since)
        assert status.bias_generation == generation
        assert f"learned state loaded (bias generation {generation})" in daemon.output()
        assert "corrupt" not in daemon.output().lower()
    assert daemon.stop() == 0, daemon.tail()
    check_state_dir(state_dir, config_hash, generation)
    # how many killed processes had saved (the file changed since the previous kill): the
    # kills hit daemons that were writing, not only ones that had just started
    saving = sum(a != b for a, b in itertools.pairwise(saved_at))
    leftovers = sorted(p.name for p in state_dir.iterdir() if p.name.endswith(".tmp"))
    print(
        f"{kills} kills, the learned state (bias generation {generation}) restored each time; "
        f"{saving} of the {kills - 1} restarted daemons killed had saved since their start; "
        f"restart to the first status {min(restart_s):.1f}-{max(restart_s):.1f} s; temp files "
        f"left by killed writes: {leftovers or 'none'}"
    )
