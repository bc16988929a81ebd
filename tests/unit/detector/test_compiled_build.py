"""The compiled build (mypyc, vcs_edge/_build.py) is the same detector as its pure-Python source:
the benchmark signals, the real cobot's logs and a run through every kernel path give the same
decisions bit for bit in both builds, under each preset, and so does a candump log through the
compiled per-frame path (decode, pairing, pipeline) and through the daemon (the frames it
sends, its counts).

The pure-Python side runs in a subprocess with VCS_EDGE_PURE_PYTHON=1 (`python -m` this module
writes its results to an .npz); this process runs the build that is installed. CI checks that it
is the compiled one (.ci/run).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vcs_edge import _build
from vcs_edge.detector import BatchResult, Detector, preset

REPO = Path(__file__).resolve().parents[3]
REAL_LOGS = REPO.parent / "shared" / "data" / "doosan-dev"
PRESETS = ("default", "level-only", "paper-literal")


def _signals() -> dict[str, tuple[Any, ...]]:
    """name -> (n_joints, t, measured, model, adapt_request, cycle_start)."""
    from bench.compute import _synthetic
    from tests.unit.detector.test_batch_and_rate import stream_input
    from vcs_edge.synthetic import make_run

    out: dict[str, tuple[Any, ...]] = {}
    t, meas, model, req, cyc = stream_input(4)  # bad samples, a gap, a contact, requests
    out["kernel-paths"] = (3, t, meas, model, req, cyc)
    bench = _synthetic(10.0, 0)  # bench.compute's detector-step input
    out["bench-compute"] = (6, bench.t, bench.measured, bench.feedforward, None, None)
    run = make_run(
        rate_hz=1000.0, duration_s=30.0, n_joints=6, seed=3,
        collisions=(("steady", 1, 3.0), ("moving", 4, 2.0)),
    )
    req = np.zeros(len(run.t), bool)
    req[len(run.t) // 10] = True  # learn over the collision-free cycles
    out["synthetic-1kHz"] = (6, run.t, run.measured, run.feedforward, req, run.cycle_start)
    if (REAL_LOGS / "free7.csv").exists():
        from bench.real import read_arrays

        for name in ("free7.csv", "collision4-dev.csv"):
            t, meas, model = read_arrays(REAL_LOGS / name)
            req = np.zeros(len(t), bool)
            req[len(t) // 2] = True
            out[f"real-{name}"] = (meas.shape[1], t, meas, model, req, None)
    return out


def _can_log_path(log: Path) -> dict[str, np.ndarray[Any, Any]]:
    """The daemon's per-frame path (decode, pairing, pipeline) over a candump log."""
    from bench.compute import CONFIG
    from vcs_edge.config import load_config
    from vcs_edge.replay.canlog import iter_can_log

    samples, decisions = [], []
    for step in iter_can_log(log, load_config(CONFIG)):
        samples.append((step.sample.t, *step.sample.measured, *step.sample.feedforward))
        if step.decision is not None:
            decisions.append(step.decision)
    result = BatchResult.from_decisions(decisions, 6)
    arrays = {f"can-log/{f.name}": getattr(result, f.name) for f in dataclasses.fields(result)}
    arrays["can-log/samples"] = np.array(samples)
    return arrays


def _daemon_path() -> dict[str, np.ndarray[Any, Any]]:
    """The daemon (dispatcher, reset guard, event ring: compiled too) fed a 6-joint run frame
    by frame on its own time stamps, a contact on joint 2 at 3 s: every frame it sends (the
    stop, status, counters) and its counts."""
    import math
    import tempfile

    from bench.daemon_latency import latency_config
    from vcs_edge.daemon import Daemon, IoWorker

    sent: list[tuple[int, bytes]] = []
    with tempfile.TemporaryDirectory() as tmp:
        config = latency_config(Path(tmp), "unused")
        codec = config.codec()
        daemon = Daemon(
            config,
            lambda msg: sent.append((msg.arbitration_id, bytes(msg.data))),
            worker=IoWorker(threaded=False),
            wall_clock=lambda: 1.7e9,
            persist=False,
        )
        daemon.start(0.0)
        for k in range(4000):
            now = k / 1000
            model = [0.8 * math.sin(now + j) + 0.5 for j in range(6)]
            meas = [m + 0.01 * math.sin(7919.0 * (k * 6 + j)) for j, m in enumerate(model)]
            if 3000 <= k < 3200:
                meas[1] += 4.0  # the contact
            for msg in codec.encode_cycle(meas, model, counter=k, t=now):
                daemon.handle_message(msg, now)
            daemon.poll(now)
        daemon.shutdown(now)
    return {
        "daemon/sent": np.array([(fid, *data.ljust(8, b"\0")) for fid, data in sent]),
        "daemon/counts": np.array(json.dumps(sorted(daemon.counts.items()))),
        "daemon/state": np.array(daemon.state.name),
    }


def _run_all(log: Path) -> dict[str, np.ndarray[Any, Any]]:
    arrays = {**_can_log_path(log), **_daemon_path()}
    for name, (n, t, meas, model, req, cyc) in _signals().items():
        for p in PRESETS:
            det = Detector(n, preset(p))
            result = det.run_batch(t, meas, model, req, cyc)
            for f in dataclasses.fields(BatchResult):
                arrays[f"{name}/{p}/{f.name}"] = getattr(result, f.name)
            arrays[f"{name}/{p}/state"] = np.array(repr(det.export_state().as_dict()))
    return arrays


def test_compiled_and_pure_python_decide_bit_for_bit(tmp_path: Path) -> None:
    if not _build.IS_COMPILED:
        pytest.skip(f"this install is pure Python ({_build.REASON}): nothing to compare")
    from bench.compute import write_candump

    log = tmp_path / "bench.log"
    write_candump(log, 5.0)  # bench.compute's candump replay input, 5 s at 1 kHz
    out = tmp_path / "pure.npz"
    env = {**os.environ, _build.PURE_ENV: "1", "PYTHONPATH": str(REPO)}
    subprocess.run(
        [sys.executable, "-m", "tests.unit.detector.test_compiled_build", str(log), str(out)],
        check=True, cwd=REPO, env=env,
    )
    pure = np.load(out)
    compiled = _run_all(log)
    assert sorted(pure.files) == sorted(compiled)
    for key, value in compiled.items():
        other = pure[key]
        assert value.dtype == other.dtype and value.shape == other.shape, key
        assert value.tobytes() == other.tobytes(), key  # bit for bit, NaN and -0.0 included
    # the comparison covered trips, learnings and rejected samples
    assert any(compiled[k].any() for k in compiled if k.endswith("/collision"))
    assert any(compiled[k][-1] >= 1 for k in compiled if k.endswith("/bias_generation"))
    assert any(compiled[k].any() for k in compiled if k.endswith("/rejected"))
    assert len(compiled["can-log/samples"]) == 5000
    from bench.compute import CONFIG
    from vcs_edge.config import load_config

    stop_id = load_config(CONFIG).protocol_frames().stop.frame_id
    assert (compiled["daemon/sent"][:, 0] == stop_id).any()  # the stop path ran


def test_the_pure_python_switch_loads_the_source() -> None:
    env = {**os.environ, _build.PURE_ENV: "1", "PYTHONPATH": str(REPO)}
    code = (
        "import vcs_edge._build as b, vcs_edge.detector.detector as d; "
        "print(b.IS_COMPILED, d.__file__)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env
    ).stdout.split()
    assert out[0] == "False" and out[1].endswith("detector.py")


def test_the_build_is_compiled_only_from_the_very_source(tmp_path: Path) -> None:
    manifest = tmp_path / _build.MANIFEST
    assert _build.decide(manifest, {_build.PURE_ENV: "1"}) == (False, "VCS_EDGE_PURE_PYTHON=1")
    assert _build.decide(manifest, {}) == (False, "not compiled at install")
    manifest.write_text('{"why": "no C compiler (cc)"}')
    assert _build.decide(manifest, {}) == (False, "not compiled at install: no C compiler (cc)")
    digests = {m: _build.source_digest(_build.source_path(m)) for m in _build.COMPILED}
    stale = {**digests, _build.COMPILED[0]: "0" * 64}
    manifest.write_text(json.dumps({"sources": stale}))
    compiled, why = _build.decide(manifest, {})
    assert not compiled
    if all(_build.has_extension(m) for m in _build.COMPILED):  # the edited module is named
        assert why.startswith(f"{_build.COMPILED[0]} changed since it was compiled"), why
        manifest.write_text(json.dumps({"sources": digests}))
        assert _build.decide(manifest, {}) == (True, "mypyc")
    else:
        assert why.startswith("no compiled extension"), why


if __name__ == "__main__":
    assert not _build.IS_COMPILED, "run with VCS_EDGE_PURE_PYTHON=1"
    np.savez(sys.argv[2], **_run_all(Path(sys.argv[1])))
