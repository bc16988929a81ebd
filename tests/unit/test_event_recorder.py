"""The event file holds, column by column, exactly the samples and decisions recorded: the
ring packs a row's floats and the worker unpacks them, so a field out of order would be a
plausible-looking but wrong file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vcs_edge.daemon.events import EventRecorder, IoWorker
from vcs_edge.detector import Decision, MotionState, SensitivityState
from vcs_edge.eventfile import FLOAT_FIELDS, event_files, read_event
from vcs_edge.frames.pairing import PairedSample
from vcs_edge.pipeline import Step

N = 3
finite = st.floats(-1e6, 1e6, allow_nan=False)
joint_floats = st.tuples(*[finite] * N)
STATES = list(MotionState)


def _step(k: int, floats: list[tuple[float, ...]], collision: tuple[bool, ...]) -> Step:
    measured, feedforward, residue, s_coll, s_ident, m_err, coll_bias = floats
    t = 0.001 * k
    decision = Decision(
        t=t,
        collision=collision,
        residue=residue,
        s_coll=s_coll,
        s_ident=s_ident,
        m_err=m_err,
        coll_bias=coll_bias,
        motion=tuple(STATES[(k + j) % len(STATES)] for j in range(N)),
        sensitivity=SensitivityState.IDLE,
        bias_generation=1,
        warming_up=False,
    )
    sample = PairedSample(t, k, measured, feedforward, True, False)
    return Step(sample, decision, t, True)


@settings(max_examples=25, deadline=None)
@given(
    rows=st.lists(
        st.tuples(st.lists(joint_floats, min_size=7, max_size=7), st.tuples(*[st.booleans()] * N)),
        min_size=1,
        max_size=12,
    ),
    state=st.integers(0, 9),
)
def test_an_event_file_holds_the_recorded_values_column_by_column(
    tmp_path_factory, rows, state
) -> None:
    directory: Path = tmp_path_factory.mktemp("events")
    recorder = EventRecorder(
        directory,
        n_joints=N,
        pre_s=10.0,
        post_s=0.0,
        max_mb=10.0,
        base_meta={},
        worker=IoWorker(threaded=False),
    )
    steps = [_step(k, floats, coll) for k, (floats, coll) in enumerate(rows)]
    for step in steps:
        recorder.add(step, state)
    last = steps[-1]
    recorder.trigger("collision", last.sample.t, last.t, 0.0, {})
    (path,) = event_files(directory)
    meta, arrays = read_event(path)
    assert meta["samples"] == len(steps)
    assert arrays["t"].tolist() == [s.sample.t for s in steps]
    for field in FLOAT_FIELDS:
        source = "sample" if field in ("measured", "feedforward") else "decision"
        expected = [list(getattr(getattr(s, source), field)) for s in steps]
        assert arrays[field].shape == (len(steps), N)
        assert arrays[field].tolist() == expected, field
    assert arrays["collision"].tolist() == [list(s.decision.collision) for s in steps]
    assert arrays["motion"].tolist() == [[m.value for m in s.decision.motion] for s in steps]
    assert (arrays["sensitivity"] == SensitivityState.IDLE.value).all()
    assert arrays["daemon_state"].tolist() == [state] * len(steps)
    assert arrays["residue"].dtype == np.float64
