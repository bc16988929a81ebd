"""Ring3, the detector's FIFO of float triples: it behaves as a deque of tuples under any
sequence of pushes and pops, across its growth."""

from __future__ import annotations

from collections import deque

from hypothesis import given
from hypothesis import strategies as st

from vcs_edge.detector.ring import Ring3


def contents(ring: Ring3) -> list[tuple[float, float, float]]:
    return [(e.a, e.b, e.c) for e in (ring.at(k) for k in range(ring.size))]


@given(st.lists(st.one_of(st.none(), st.floats(allow_nan=False)), max_size=400))
def test_a_ring_is_a_fifo(ops: list[float | None]) -> None:
    ring, model = Ring3(), deque()  # type: deque[tuple[float, float, float]]
    for op in ops:
        if op is None:  # pop
            if model:
                model.popleft()
                ring.pop()
        else:
            ring.push(op, -op, 2 * op)
            model.append((op, -op, 2 * op))
        assert ring.size == len(model)
        assert contents(ring) == list(model)


def test_it_grows_past_its_capacity_keeping_the_order() -> None:
    ring = Ring3()
    start = ring.capacity
    for k in range(start - 3):
        ring.push(k, 0.0, 0.0)
    for _ in range(start - 5):
        ring.pop()  # the head is now near the end of the lists: the next pushes wrap
    for k in range(start - 3, 3 * start):
        ring.push(k, 0.0, 0.0)
    assert ring.capacity == 4 * start
    assert [t for t, _, _ in contents(ring)] == list(range(start - 5, 3 * start))
    ring.clear()
    assert ring.size == 0 and contents(ring) == []
