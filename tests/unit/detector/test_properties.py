"""Property tests through Detector: any joint count, finite currents, rates of 100–2000 Hz
with jitter.

Signals come from a seeded generator whose shape (steps, ramps, sines, noise, spikes, offsets
per joint) and scale hypothesis draws; currents are bounded to ±1 kA (see
test_input_handling.test_huge_finite_inputs_do_not_blind_the_detector for what happens near the
float range).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from tests.unit.detector.helpers import erlang_inverse
from vcs_edge.detector import (
    DEFAULT,
    LEVEL_ONLY,
    PAPER_LITERAL,
    BiasGuard,
    Detector,
    Sample,
)
from vcs_edge.detector.filters import section_omega

SETTINGS = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)


@st.composite
def timeline(draw, max_samples: int = 300) -> np.ndarray:
    rate = draw(st.floats(100.0, 2000.0))
    jitter = draw(st.floats(0.0, 0.4))
    n = draw(st.integers(20, max_samples))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    dts = (1.0 / rate) * (1.0 + rng.uniform(-jitter, jitter, n))
    return np.concatenate([[draw(st.floats(-100.0, 100.0))], dts[1:]]).cumsum()


@st.composite
def currents(draw, t: np.ndarray, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """I_DM and I, each a mix of random components per joint."""
    seed = draw(st.integers(0, 2**32 - 1))
    scale = draw(st.sampled_from([0.01, 1.0, 30.0, 1000.0]))
    rng = np.random.default_rng(seed)
    tt = (t - t[0])[:, None]
    n = len(t)

    def mix() -> np.ndarray:
        x = rng.uniform(-1, 1, n_joints) * np.ones((n, 1))
        x = x + rng.uniform(-1, 1, n_joints) * np.sin(2 * np.pi * rng.uniform(0.1, 30, n_joints)
                                                     * tt)
        x = x + rng.uniform(-10, 10, n_joints) * tt
        steps = rng.integers(0, n, n_joints)
        x = x + np.where(np.arange(n)[:, None] >= steps, rng.uniform(-2, 2, n_joints), 0.0)
        spikes = rng.random((n, n_joints)) < 0.01
        x = x + spikes * rng.uniform(-5, 5, (n, n_joints))
        x = x + rng.normal(0, rng.uniform(0, 0.2), (n, n_joints))
        return np.clip(scale * x, -1000.0, 1000.0)

    model = mix()
    kind = draw(st.sampled_from(["independent", "model plus residue", "rising residue"]))
    if kind == "independent":
        measured = mix()
    elif kind == "model plus residue":
        measured = model + 0.1 * mix()
    else:  # |R| keeps growing: new virtual collisions, new Coll_ident commits
        measured = model + 0.1 * mix() + rng.uniform(1, 20, n_joints) * tt
    return measured, model


def run(det: Detector, t, measured, model, req=None):
    return [
        det.step(Sample(float(t[k]), measured[k].tolist(), model[k].tolist(),
                        bool(req[k]) if req is not None else False))
        for k in range(len(t))
    ]


@SETTINGS
@given(data=st.data(), n_joints=st.integers(1, 12))
def test_s_coll_is_positive_and_finite(data, n_joints: int) -> None:
    t = data.draw(timeline())
    measured, model = data.draw(currents(t, n_joints))
    req = np.zeros(len(t), bool)
    req[data.draw(st.integers(0, len(t) - 1))] = data.draw(st.booleans())
    p = DEFAULT.with_overrides(learning_time_s=data.draw(st.floats(0.01, 0.2)), max_gap_s=1.0)
    for d in run(Detector(n_joints, p), t, measured, model, req):
        assert not d.rejected
        assert all(math.isfinite(s) and s > 0.0 for s in d.s_coll)
        # the documented floor: S_coll ≥ α·(m̂err + floor) > 0 (D6, D8)
        for s, m in zip(d.s_coll, d.m_err, strict=True):
            assert s >= p.alpha * (m + 0.15) * (1 - 1e-12)


@SETTINGS
@given(
    data=st.data(),
    n_joints=st.integers(1, 12),
    alpha=st.floats(1.0, 1.5),
    floor=st.floats(0.0, 0.5),
    confirm=st.sampled_from([0.0, 0.005, 0.02]),
)
def test_committed_ident_guard_invariant(data, n_joints, alpha, floor, confirm) -> None:
    """D6 with BiasGuard.COMMITTED_IDENT: after a set service, on every sample,

    * the applied bias is max(eq. 14's Coll_bias, committed Coll_ident, floor);
    * S_coll = α·(m̂err + applied bias) ≥ α·(m̂err + committed) and ≥ α·(m̂err + floor);
    * whenever no Coll_ident was pending at the start of the sample, S_coll ≥ S_ident.
    """
    t = data.draw(timeline())
    measured, model = data.draw(currents(t, n_joints))
    p = LEVEL_ONLY.with_overrides(
        alpha=alpha, coll_bias_floor_a=floor, confirm_s=confirm, learning_time_s=0.02,
        warmup_s=data.draw(st.sampled_from([0.0, 0.05])),
        tau_a_s=data.draw(st.floats(0.05, 100.0)), max_gap_s=1.0,
        bias_guard=BiasGuard.COMMITTED_IDENT,
    )
    det = Detector(n_joints, p)
    seen_set = False
    committed_at_set: list[float] | None = None
    for k in range(len(t)):
        quiet = [j.level.bias.pending == j.level.bias.committed for j in det._joints]
        d = det.step(Sample(float(t[k]), measured[k].tolist(), model[k].tolist(), k == 0))
        if d.bias_generation == 0:
            continue
        seen_set = True
        if committed_at_set is None:
            committed_at_set = [j.level.bias.committed for j in det._joints]
        for j, joint in enumerate(det._joints):
            b = joint.level.bias
            applied = max(b.coll_bias, b.committed, floor)
            assert d.coll_bias[j] == applied
            assert d.s_coll[j] == alpha * (d.m_err[j] + applied)
            assert d.s_coll[j] >= alpha * (d.m_err[j] + b.committed)
            assert d.s_coll[j] >= alpha * (d.m_err[j] + floor)
            if quiet[j]:
                assert d.s_coll[j] >= d.s_ident[j] * (1 - 1e-12)
    assume(seen_set)
    assert committed_at_set is not None
    if any(j.level.bias.committed > c for j, c in zip(det._joints, committed_at_set, strict=True)):
        event("a new Coll_ident was committed after the set")


@SETTINGS
@given(
    data=st.data(),
    n_joints=st.integers(1, 12),
    base=st.sampled_from(["default", "paper-literal", "raw residue", "order 1", "order 4"]),
)
def test_no_trip_ever_when_measured_equals_model(data, n_joints, base) -> None:
    p = {
        "default": DEFAULT,
        "paper-literal": PAPER_LITERAL,
        "raw residue": DEFAULT.with_overrides(residue_filtered=False),
        "order 1": DEFAULT.with_overrides(filter_order=1, warmup_s=0.0),
        "order 4": DEFAULT.with_overrides(filter_order=4, coll_bias_floor_a=0.0,
                                          coll_bias0_a=0.0),
    }[base].with_overrides(learning_time_s=0.05)
    t = data.draw(timeline())
    _, model = data.draw(currents(t, n_joints))
    req = np.zeros(len(t), bool)
    req[::50] = True
    for d in run(Detector(n_joints, p), t, model, model, req):
        assert d.residue == (0.0,) * n_joints
        assert not d.any_collision


@SETTINGS
@given(
    n_joints=st.integers(1, 12),
    rate=st.floats(100.0, 2000.0),
    jitter=st.floats(0.0, 0.3),
    k=st.floats(1.2, 20.0),
    order=st.integers(1, 4),
    cutoff=st.floats(10.0, 20.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_residue_step_trips_within_the_derived_bound(n_joints, rate, jitter, k, order, cutoff,
                                                      seed) -> None:
    """A steady joint (I_DM constant) with a constant residue r0, |r0| < Coll_bias0, gets a step
    of the residue to ±k·S_max, S_max = α·(|r0| + Coll_bias0) ≥ S_coll (m̂err averages maxima
    of |R| = |r0|). Bound on the trip time after the first step sample:

    * the filtered residue reaches 1/k of the step no later than the Erlang time
      x(1/k)/ω plus one sample interval (the bracket of test_filters);
    * meanwhile S_coll cannot rise: m̂err sees the residue estimator_delay_s later, Coll_bias
      only changes at a commit (no request here), the bias floor is below Coll_bias0.

    The bound holds if it is shorter than estimator_delay_s, which the parameters ensure.
    """
    p = LEVEL_ONLY.with_overrides(filter_order=order, filter_cutoff_hz=cutoff)
    rng = np.random.default_rng(seed)
    dt_nom = 1.0 / rate
    n_pre = int(0.56 / dt_nom)  # past the 0.5 s warm-up
    n_post = int(0.08 / dt_nom) + 2
    dts = dt_nom * (1 + rng.uniform(-jitter, jitter, n_pre + n_post))
    t = np.concatenate([[0.0], dts[1:]]).cumsum()
    level = rng.uniform(-50, 50, n_joints)
    r0 = rng.uniform(-0.9, 0.9, n_joints)
    s_max = p.alpha * (np.abs(r0) + 1.0)
    sign = np.where(r0 >= 0, 1.0, -1.0)
    r1 = sign * k * s_max
    resid = np.where(np.arange(len(t))[:, None] < n_pre, r0, r1)
    model = np.broadcast_to(level, (len(t), n_joints))
    dec = run(Detector(n_joints, p), t, model + resid, model)
    w = section_omega(cutoff, order)
    bound = erlang_inverse(1.0 / k, order) / w + float(dts.max())
    assert bound < p.estimator_delay_s
    t_step = t[n_pre]
    for j in range(n_joints):
        pre = [d.s_coll[j] for d in dec[:n_pre] if not d.warming_up]
        assert max(pre) <= s_max[j] * (1 + 1e-9)
        assert not any(d.collision[j] for d in dec[:n_pre])
        trips = [d.t for d in dec[n_pre:] if d.collision[j]]
        assert trips, f"joint {j} never tripped"
        assert trips[0] - t_step <= bound + 1e-9


def test_step_bound_example() -> None:
    """The default filter at 1 kHz: a step of 2·S_coll trips within 12.5 ms (11.5 + 1)."""
    w = section_omega(DEFAULT.filter_cutoff_hz, DEFAULT.filter_order)
    assert erlang_inverse(0.5, 2) / w + 1e-3 == pytest.approx(0.0125, abs=3e-4)
