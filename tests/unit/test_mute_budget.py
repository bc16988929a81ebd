"""The mute budget (vcs_edge/daemon/mute.py): at most ``budget`` muted seconds in any window."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from vcs_edge.daemon.mute import MuteBudget


def test_a_mute_takes_what_is_left_and_nothing_is_left_after_the_budget() -> None:
    b = MuteBudget(60.0, 600.0)
    assert b.grant(0.0, 45.0) == 45.0
    b.end(45.0)
    assert b.left(45.0) == 15.0
    assert b.grant(50.0, 45.0) == 15.0  # UNMUTE + MUTE: only the rest of the budget
    b.end(65.0)
    assert b.left(100.0) == 0.0
    assert b.grant(100.0, 45.0) == 0.0  # refused


def test_the_window_slides() -> None:
    b = MuteBudget(60.0, 600.0)
    assert b.grant(0.0, 60.0) == 60.0
    b.end(60.0)
    assert b.left(599.0) == 0.0
    assert b.left(630.0) == 30.0  # half of the first mute is out of the window
    assert b.left(660.0) == 60.0


def test_an_early_unmute_returns_the_unused_time() -> None:
    b = MuteBudget(60.0, 600.0)
    assert b.grant(0.0, 60.0) == 60.0
    b.end(10.0)
    assert b.left(10.0) == 50.0


def test_the_running_mute_counts() -> None:
    b = MuteBudget(60.0, 600.0)
    b.grant(0.0, 60.0)
    assert b.used(20.0) == 20.0 and b.left(20.0) == 40.0


@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 100.0),  # pause before the MUTE
            st.floats(0.0, 100.0),  # requested length (mute_max_s)
            st.floats(0.0, 1.0),  # fraction of the grant used before UNMUTE
        ),
        max_size=30,
    )
)
def test_no_window_holds_more_than_the_budget(plan: list[tuple[float, float, float]]) -> None:
    budget, window = 30.0, 120.0
    b = MuteBudget(budget, window)
    now = 0.0
    spans = []
    for pause, ask, used in plan:
        now += pause
        length = b.grant(now, ask)
        assert 0.0 <= length <= ask
        if length > 0:
            end = now + used * length
            spans.append((now, end))
            b.end(end)
            now = end
    # every window ending at a span's end (where muted time peaks) holds at most the budget
    for _, t in spans:
        muted = sum(max(0.0, min(e, t) - max(s, t - window)) for s, e in spans)
        assert muted <= budget + 1e-6
