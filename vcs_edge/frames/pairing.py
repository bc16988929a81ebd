"""Assemble one sample per control cycle from the decoded frames (pure logic, no I/O, no clock).

A cycle is complete when every slot of the :class:`~vcs_edge.frames.codec.CycleLayout` has
arrived; only complete cycles become a :class:`PairedSample`, so a sample never lacks a joint.
Time is taken from the frame timestamps only.

**Counter mode** (the protocol has a cycle counter, modulus M): frames are grouped by counter.

* Counters are compared relative to ``ref``, the counter of the newest *closed* cycle (emitted or
  dropped), and ``head``, the counter of the newest open cycle (``ref`` when none is open). A
  frame **fits** the stream when its counter is at most ``max_jump`` (J, default 1) ahead of
  ``head`` (and at most M/2 ahead of ``ref``): it joins or opens its cycle. A frame at most
  ``max(max_open, J)`` behind ``ref`` (``ref`` itself included) is for a closed cycle: counted
  ``late`` and ignored. The first frame (at start and after a resync) sets ``ref`` to its
  counter - 1; until a cycle has closed, only that counter is late.
* Any other counter is a **jump** (cycles skipped, a new counter phase, or a stray frame). The
  frame is held as *tentative*; nothing else changes. Only the **next frame** can confirm it: a
  different frame of the same cycle or of one of the J cycles after it. Confirmed, the jump is
  adopted: ahead of ``ref`` by at most M/2 (once a cycle has closed since the last resync), the
  open cycles are dropped as incomplete and the skipped counter values are counted ``missed``,
  as for any gap; behind, or before any cycle has closed, it is a new counter phase (a restarted
  sender): the open cycles are dropped and ``resyncs`` is counted. Then the held frame and the
  confirming one are paired as usual, so nothing of the new phase is lost (with a one-frame
  cycle the held cycle is counted incomplete: :meth:`Pairer.push` returns one sample at most).
  Not confirmed (the next frame fits the stream, is late, or is another unrelated jump, which
  is then held in its place), the held frame is dropped and counted ``counter_jumps``
  (:attr:`RejectReason.COUNTER_JUMP`, :attr:`Pairer.last_reject`). A repeat of the held frame
  itself is a ``duplicate`` and does not confirm it. So one stray frame, whatever its counter,
  can neither move ``ref`` nor make the genuine frames late: it costs at most one cycle for
  its counter, and one more if it contradicts a genuine frame (a conflict, below).
* At most ``max_open`` cycles are assembled at once (frames of cycle k+1 may overtake the last
  frame of cycle k). Opening one more drops the oldest as incomplete.
* An open cycle whose first frame is more than ``max_age_s`` older than the newest frame is
  dropped as incomplete.
* When a cycle completes it is emitted and every older open cycle is dropped as incomplete:
  samples leave in counter order, never out of order.
* Counter values skipped between two closed cycles (no frame at all) are counted ``missed``.
* A second frame for a slot of an open cycle is counted ``duplicate`` and ignored (first wins).
  If its content differs (a second transmitter on the ID, a faulty node), it is also a
  **conflict**: counted per CAN ID (:attr:`Pairer.conflicts_by_id`), and the cycle is dropped
  as incomplete when it completes (nobody can tell which of the two frames is genuine). A frame
  for the cycle just emitted that differs from the one used is a conflict too (the sample has
  left; the count is what the daemon acts on). Armed is one signal of one frame
  (``CodecSpec.armed``), so two frames disagreeing on it are such a conflict. Counter mode
  only: in time-window mode a second frame in the window cannot be told from the next cycle's
  under a stuck clock, so it stays a plain duplicate (first wins).
* A frame for a cycle older than the newest open one is counted ``reordered`` (still used).
* A silence of more than ``resync_gap_s`` between frames forgets the counter history (open
  cycles dropped as incomplete, a held frame dropped): a restarted sender may start at any
  counter. Keep ``resync_gap_s`` below (M/2) control periods, so that a gap cannot alias.

**Time-window mode** (no counter): a cycle starts with a frame that fits no open cycle and
takes the frames arriving within ``window_s`` of its first frame. A frame after the window
closes the open cycle (incomplete unless complete) and starts the next one. A repeated slot
within the window is a ``duplicate``; a frame within the window of the last emitted cycle is
``late``. Whole cycles lost cannot be seen without a period, so ``missed`` stays 0 there; the
daemon watches the time between samples. Choose ``burst < window_s < period - burst``.

Dropped and missed cycles both count towards ``consecutive_incomplete``, which a sample resets;
``PairedSample.gap`` says how many cycles were lost just before it. The daemon decides when a run is
a fault (:attr:`Pairer.fault` uses ``fault_after``).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from vcs_edge.errors import ConfigError
from vcs_edge.frames.codec import CycleLayout, FramePart
from vcs_edge.frames.rejects import FrameRejected, RejectReason


@dataclass(frozen=True, slots=True)
class PairingConfig:
    """Pairing parameters; the defaults suit a 1 kHz control cycle.

    ``max_jump`` (counter mode): how far ahead of the newest open cycle a frame may open a cycle
    at once (1: the next cycle; a whole cycle skipped then needs the next frame to confirm it).
    M/2 - 1 or more (M the counter modulus) takes every counter up to M/2 ahead at once, as
    before the tentative rule.
    """

    window_s: float = 0.0005
    max_open: int = 2
    max_age_s: float = 0.005
    resync_gap_s: float = 0.02
    fault_after: int = 5
    max_jump: int = 1
    disarm_after: int = 3
    """Consecutive unarmed cycles before an armed robot counts as disarmed (the pipeline's
    rule: a stray or spoofed Armed = 0 cycle cannot send the daemon IDLE and the detector
    into a new warm-up)."""


@dataclass(slots=True)
class PairedSample:
    """One control cycle: ``t`` (s) is the timestamp of the frame that completed it; currents in
    amperes, indexed by joint. ``counter`` is the protocol's cycle counter (``None`` in
    time-window mode). ``gap``: cycles dropped or missed right before this one.

    Read-only by convention (not ``frozen``: one is built per control cycle, see
    :class:`~vcs_edge.frames.codec.FramePart`)."""

    t: float
    counter: int | None
    measured: tuple[float, ...]
    feedforward: tuple[float, ...]
    armed: bool
    cycle_start: bool
    gap: int = 0


@dataclass(frozen=True, slots=True)
class PairingStats:
    """Counts since construction; ``consecutive_incomplete`` is the current run.
    ``counter_jumps``: frames dropped because their counter jumped and the next frame did not
    confirm it (reason :attr:`RejectReason.COUNTER_JUMP`)."""

    samples: int
    incomplete: int
    missed: int
    duplicate: int
    late: int
    reordered: int
    resyncs: int
    consecutive_incomplete: int
    counter_jumps: int = 0


class _Open:
    __slots__ = ("conflict", "counter", "mask", "parts", "t_first")

    def __init__(self, counter: int | None, t_first: float, n_slots: int) -> None:
        self.counter = counter
        self.t_first = t_first
        self.mask = 0
        self.parts: list[FramePart | None] = [None] * n_slots
        self.conflict = False


def _differs(a: FramePart | None, b: FramePart) -> bool:
    """Two frames for one slot and cycle with different content (a repeat is not)."""
    return a is not None and (
        a.measured != b.measured
        or a.feedforward != b.feedforward
        or a.armed != b.armed
        or a.cycle_start != b.cycle_start
    )


class Pairer:
    """Feed every decoded :class:`FramePart` to :meth:`push`; it returns a
    :class:`PairedSample` when a cycle completes, else ``None``."""

    def __init__(self, layout: CycleLayout, config: PairingConfig | None = None) -> None:
        config = config or PairingConfig()
        _check_config(config)
        self.layout = layout
        self.config = config
        self._modulus = layout.counter_modulus
        self._n_slots = len(layout.slots)
        self._full = layout.complete_mask
        self._meas_idx = tuple(s.measured_joints for s in layout.slots)
        self._ff_idx = tuple(s.feedforward_joints for s in layout.slots)
        # The usual layout: the slots' joints, in slot order, are joints 0..n-1 (the default
        # protocol, the CiA 402 example): a sample's values are the parts' values concatenated.
        every = tuple(range(layout.n_joints))
        self._concat = sum(self._meas_idx, ()) == every and sum(self._ff_idx, ()) == every
        self._armed_slot = next((s.index for s in layout.slots if s.has_armed), None)
        self._start_slot = next((s.index for s in layout.slots if s.has_cycle_start), None)
        self._open: list[_Open] = []  # counter mode: oldest first
        self._ref: int | None = None  # counter of the newest closed cycle
        self._jump = config.max_jump
        modulus = self._modulus or 2
        self._half = modulus // 2
        # Late window once a cycle has closed: max(max_open, J) behind ref (a cycle open together
        # with ref's, or closed by overtaking), never overlapping the forward half.
        behind = max(config.max_open, config.max_jump)
        self._late_anchored = modulus - min(behind, modulus - 1 - self._half)
        self._late_from = modulus  # d >= this is late; before any cycle closed only d == 0
        self._anchored = False  # a cycle has closed since the first frame (ref is real)
        self._cand: FramePart | None = None  # the tentative frame of a counter jump
        self.last_reject: FrameRejected | None = None
        """The latest frame dropped as an unconfirmed counter jump (for rate-limited logs)."""
        self._last_t: float | None = None
        self._last_emitted_t: float | None = None  # time-window mode: first frame of last sample
        self._samples = 0
        self._incomplete = 0
        self._missed = 0
        self._duplicate = 0
        self._late = 0
        self._reordered = 0
        self._resyncs = 0
        self._jumps = 0
        self._run = 0
        self._gap = 0  # cycles lost since the last sample (becomes PairedSample.gap)
        self._emitted: _Open | None = None  # the last cycle emitted (late frames are compared)
        self.conflicts = 0
        """Frames that contradicted another frame of their slot and cycle (see the module)."""
        self.conflicts_by_id: Counter[int] = Counter()
        self.last_conflict = ""
        """What the latest conflict was, for rate-limited logs."""
        self.late_conflicts = 0
        """Conflicts with a cycle already emitted (its sample may have been polluted)."""

    # --- public ----------------------------------------------------------------------------

    @property
    def consecutive_incomplete(self) -> int:
        return self._run

    @property
    def fault(self) -> bool:
        """``consecutive_incomplete >= fault_after``."""
        return self._run >= self.config.fault_after

    @property
    def resyncs(self) -> int:
        """Resyncs so far (``stats().resyncs`` without building the stats)."""
        return self._resyncs

    def stats(self) -> PairingStats:
        return PairingStats(
            samples=self._samples,
            incomplete=self._incomplete,
            missed=self._missed,
            duplicate=self._duplicate,
            late=self._late,
            reordered=self._reordered,
            resyncs=self._resyncs,
            consecutive_incomplete=self._run,
            counter_jumps=self._jumps,
        )

    def flush(self) -> None:
        """Drop every open cycle as incomplete and forget the counter history (call on input
        loss, e.g. a receive timeout, before frames resume). A held tentative frame is dropped
        (``counter_jumps``)."""
        if self._cand is not None:
            self._drop_tentative()
        for _ in self._open:
            self._lose(1, dropped=True)
        self._open.clear()
        self._ref = None
        self._anchored = False
        self._late_from = self._modulus or 2
        self._last_t = None
        self._last_emitted_t = None
        self._emitted = None

    def push(self, part: FramePart) -> PairedSample | None:
        if self._modulus is None:
            return self._push_window(part)
        return self._push_counter(part, self._modulus)

    # --- counter mode ----------------------------------------------------------------------

    def _push_counter(self, part: FramePart, modulus: int) -> PairedSample | None:
        t = part.t
        c = part.counter
        assert c is not None, "layout has a cycle counter but the frame carries none"
        cfg = self.config
        if self._last_t is not None and t - self._last_t > cfg.resync_gap_s:
            self._resyncs += 1
            self.flush()
        self._last_t = t
        if self._ref is None:
            self._ref = (c - 1) % modulus  # a virtual closed cycle just before the first frame
        opened = self._open
        while opened and t - opened[0].t_first > cfg.max_age_s:
            oldest = opened[0].counter
            assert oldest is not None
            self._close_through(oldest, modulus)
        ref = self._ref
        d = (c - ref) % modulus
        if d == 0 or d >= self._late_from:
            if self._cand is not None:
                self._drop_tentative()
            self._late += 1
            emitted = self._emitted
            if d == 0 and emitted is not None and emitted.counter == c:
                self._check_late(emitted, part)
            return None
        limit = self._jump
        if opened:
            limit += (opened[-1].counter - ref) % modulus  # type: ignore[operator]
        if d > limit or d > self._half:
            return self._jumped(part, c, modulus)
        if self._cand is not None:
            self._drop_tentative()
        cycle = None
        for position, candidate in enumerate(opened):
            if candidate.counter == c:
                cycle = candidate
                if position != len(opened) - 1:
                    self._reordered += 1
                break
        if cycle is None:
            cycle = _Open(c, t, self._n_slots)
            position = len(opened)
            while position and (opened[position - 1].counter - ref) % modulus > d:  # type: ignore[operator]
                position -= 1
            if position != len(opened):
                self._reordered += 1
            opened.insert(position, cycle)
            while len(opened) > cfg.max_open:
                oldest = opened[0].counter
                assert oldest is not None
                self._close_through(oldest, modulus)
            if cycle not in opened:  # it was the oldest and has just been dropped
                return None
        bit = 1 << part.slot
        if cycle.mask & bit:
            self._duplicate += 1
            if _differs(cycle.parts[part.slot], part):
                self._conflict(part, cycle, "a second, different frame in cycle")
            return None
        cycle.mask |= bit
        cycle.parts[part.slot] = part
        if cycle.mask != self._full:
            return None
        if cycle.conflict:
            self._close_through(c, modulus)  # dropped: neither frame can be trusted
            return None
        self._close_through(c, modulus, emit=cycle)
        self._emitted = cycle
        return self._sample(cycle, t, c)

    def _jumped(self, part: FramePart, c: int, modulus: int) -> PairedSample | None:
        """A frame whose counter does not fit the stream: confirm the held one, or be held."""
        cand = self._cand
        if cand is not None:
            e = (c - cand.counter) % modulus  # type: ignore[operator]
            if e == 0 and part.slot == cand.slot:
                self._duplicate += 1  # the same frame again confirms nothing
                return None
            if e <= self._jump:
                return self._adopt(cand, part, modulus)
            self._drop_tentative()
        self._cand = part
        return None

    def _adopt(self, cand: FramePart, part: FramePart, modulus: int) -> PairedSample | None:
        """``part`` confirms the jump to ``cand``'s counter: re-anchor, then pair both."""
        self._cand = None
        c = cand.counter
        ref = self._ref
        assert c is not None and ref is not None
        before = (c - 1) % modulus
        if self._anchored and (c - ref) % modulus <= self._half:
            self._close_through(before, modulus)  # lost cycles: open ones dropped, rest missed
        else:  # a new counter phase: the counter difference means nothing
            self._resyncs += 1
            self._emitted = None
            for _ in self._open:
                self._lose(1, dropped=True)
            self._open.clear()
            self._ref = before
            self._anchored = True
            self._late_from = self._late_anchored
        if self._n_slots == 1:  # both frames complete a cycle; push returns one sample
            self._lose(1, dropped=True)
            self._ref = c
        else:
            self._push_counter(cand, modulus)  # one frame of several: completes nothing
        return self._push_counter(part, modulus)

    def _drop_tentative(self) -> None:
        cand = self._cand
        assert cand is not None
        self._cand = None
        self._jumps += 1
        slot = self.layout.slots[cand.slot]
        self.last_reject = FrameRejected(
            RejectReason.COUNTER_JUMP,
            slot.frame_id,
            f"{slot.message}: cycle counter {cand.counter} jumped from {self._ref} "
            "and the next frame did not confirm it",
        )

    def _close_through(self, c: int, modulus: int, emit: _Open | None = None) -> None:
        """Close every cycle up to and including ``c``: open ones are dropped (except ``emit``),
        counter values with no frame are missed. Then ``ref = c`` (a real closed cycle)."""
        ref = self._ref
        assert ref is not None
        d = (c - ref) % modulus
        opened = self._open
        older = target = 0
        keep = []
        for o in opened:  # one pass, in order: older than c, c itself, or newer (kept)
            if (o.counter - ref) % modulus < d:  # type: ignore[operator]
                older += 1
            elif o.counter == c:
                target += 1
            else:
                keep.append(o)
        dropped = older if emit is not None else older + target
        if dropped:
            self._lose(dropped, dropped=True)
        missed = d - older - target
        if missed > 0:
            self._lose(missed, dropped=False)
        opened[:] = keep  # in place: callers hold it
        self._ref = c
        if not self._anchored:
            self._anchored = True
            self._late_from = self._late_anchored

    # --- time-window mode ------------------------------------------------------------------

    def _push_window(self, part: FramePart) -> PairedSample | None:
        t = part.t
        window = self.config.window_s
        bit = 1 << part.slot
        if self._open:
            cycle = self._open[0]
            if abs(t - cycle.t_first) <= window:
                if cycle.mask & bit:
                    # No conflict here: without a counter, a second transmitter cannot be told
                    # from the next cycle's frame under a stuck clock (first wins, as before).
                    self._duplicate += 1
                    return None
                return self._add_window(cycle, part, bit)
            self._open.clear()
            self._lose(1, dropped=True)
        elif self._last_emitted_t is not None and abs(t - self._last_emitted_t) <= window:
            self._late += 1
            return None
        cycle = _Open(None, t, self._n_slots)
        self._open.append(cycle)
        return self._add_window(cycle, part, bit)

    def _add_window(self, cycle: _Open, part: FramePart, bit: int) -> PairedSample | None:
        cycle.mask |= bit
        cycle.parts[part.slot] = part
        if cycle.mask != self._full:
            return None
        self._open.clear()
        self._last_emitted_t = cycle.t_first
        return self._sample(cycle, part.t, None)

    # --- shared ----------------------------------------------------------------------------

    def _conflict(self, part: FramePart, cycle: _Open | None, what: str) -> None:
        slot = self.layout.slots[part.slot]
        self.conflicts += 1
        self.conflicts_by_id[slot.frame_id] += 1
        where = "" if part.counter is None else f" {part.counter}"
        self.last_conflict = f"{slot.message} (0x{slot.frame_id:03X}): {what}{where}"
        if cycle is not None:
            cycle.conflict = True

    def _check_late(self, emitted: _Open, part: FramePart) -> None:
        if _differs(emitted.parts[part.slot], part):
            self._conflict(part, None, "a different frame after its cycle was used,")
            self.late_conflicts += 1  # the sample that left may be polluted

    def _lose(self, n: int, *, dropped: bool) -> None:
        if dropped:
            self._incomplete += n
        else:
            self._missed += n
        self._run += n
        self._gap += n

    def _sample(self, cycle: _Open, t: float, counter: int | None) -> PairedSample:
        parts = cycle.parts
        if self._concat:
            measured: tuple[float, ...] = ()
            feedforward: tuple[float, ...] = ()
            for part in parts:
                assert part is not None
                measured += part.measured
                feedforward += part.feedforward
        else:
            measured, feedforward = self._scatter(parts)
        armed = True
        if self._armed_slot is not None:
            armed = bool(parts[self._armed_slot].armed)  # type: ignore[union-attr]
        cycle_start = False
        if self._start_slot is not None:
            cycle_start = bool(parts[self._start_slot].cycle_start)  # type: ignore[union-attr]
        gap = self._gap
        self._gap = 0
        self._run = 0
        self._samples += 1
        return PairedSample(t, counter, measured, feedforward, armed, cycle_start, gap)

    def _scatter(
        self, parts: list[FramePart | None]
    ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        n = self.layout.n_joints
        measured = [math.nan] * n
        feedforward = [math.nan] * n
        for slot, part in enumerate(parts):
            assert part is not None
            for j, v in zip(self._meas_idx[slot], part.measured, strict=True):
                measured[j] = v
            for j, v in zip(self._ff_idx[slot], part.feedforward, strict=True):
                feedforward[j] = v
        return tuple(measured), tuple(feedforward)


def _check_config(config: PairingConfig) -> None:
    checks = (
        ("window_s", config.window_s > 0 and math.isfinite(config.window_s)),
        ("max_open", config.max_open >= 1),
        ("max_age_s", config.max_age_s > 0),
        ("resync_gap_s", config.resync_gap_s > 0),
        ("fault_after", config.fault_after >= 1),
        ("max_jump", config.max_jump >= 1),
        ("disarm_after", config.disarm_after >= 1),
    )
    for key, ok in checks:
        if not ok:
            raise ConfigError(f"invalid value {getattr(config, key)!r}", key=f"pairing.{key}")
