"""A FIFO of (a, b, c) float triples: the detector's delay lines and sample buffers.

A ring of preallocated :class:`Triple` objects, rather than a deque of tuples: a push writes
three floats into the slot's existing object, so the steady state allocates nothing, and in the
compiled build (vcs_edge/_build.py) the three are native doubles in one object, which a pop
reads back from one place in memory (a second's buffer of twelve joints is larger than the
cache). It grows by doubling when full and never shrinks (a delay line holds
``estimator_delay_s`` of samples, so it reaches its size within the first second).
"""

from __future__ import annotations

from typing import Final

_INITIAL_CAPACITY: Final = 64


class Triple:
    __slots__ = ("a", "b", "c")

    def __init__(self, a: float, b: float, c: float) -> None:
        self.a = a
        self.b = b
        self.c = c


class Ring3:
    __slots__ = ("capacity", "head", "items", "size")

    def __init__(self) -> None:
        self.capacity = _INITIAL_CAPACITY
        self.items = [Triple(0.0, 0.0, 0.0) for _ in range(_INITIAL_CAPACITY)]
        self.head = 0  # index of the oldest entry
        self.size = 0

    def clear(self) -> None:
        self.head = 0
        self.size = 0

    def push(self, a: float, b: float, c: float) -> None:
        """Append at the back (the newest entry)."""
        if self.size == self.capacity:
            self._grow()
        k = self.head + self.size
        if k >= self.capacity:
            k -= self.capacity
        slot = self.items[k]
        slot.a = a
        slot.b = b
        slot.c = c
        self.size += 1

    def pop(self) -> None:
        """Drop the front (the oldest entry); read it first with :meth:`at`."""
        self.head += 1
        if self.head == self.capacity:
            self.head = 0
        self.size -= 1

    def at(self, k: int) -> Triple:
        """The k-th oldest entry (0: the front); valid until the next push."""
        k += self.head
        return self.items[k - self.capacity if k >= self.capacity else k]

    def _grow(self) -> None:
        live = [self.at(k) for k in range(self.size)]
        spare = [Triple(0.0, 0.0, 0.0) for _ in range(self.capacity)]
        self.items = live + spare
        self.head = 0
        self.capacity *= 2
