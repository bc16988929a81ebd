"""Event files: a window of signals around each collision and fault, written off the stop path.

The file format and its readers are :mod:`vcs_edge.eventfile` (``plot`` and the CLI read them
without the daemon). The pre-window (``events.pre_s``) is a ring of the last samples; the
post-window (``events.post_s``) is collected after the trigger, and the file is written by the
:class:`IoWorker` thread, so the stop frame never waits for disk. Retention: after each write
the oldest files are deleted until the directory holds at most ``events.max_mb``. Then the
``on_written(path, meta)`` hook runs, in the worker too (the journal entry, :mod:`.journal`).
"""

from __future__ import annotations

import functools
import io
import json
import logging
import math
import os
import queue
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vcs_edge.eventfile import FLOAT_FIELDS, SUFFIX, Row, event_arrays, event_files
from vcs_edge.fileio import atomic_write
from vcs_edge.pipeline import Step

log = logging.getLogger(__name__)

MAX_RATE_HZ = 10_000
"""The fastest control rate the pre-window ring is sized for (rows = pre_s · this)."""


class IoWorker:
    """One background thread for file writes (events, state). Jobs never raise into the loop:
    a failing job is logged and counted."""

    def __init__(self, *, threaded: bool = True) -> None:
        self.failures = 0
        self.done = 0
        self._threaded = threaded
        self._queue: queue.Queue[Callable[[], object] | None] = queue.Queue()
        self._thread: threading.Thread | None = None  # started by the first job

    def submit(self, job: Callable[[], object]) -> None:
        if not self._threaded:
            self._do(job)
            return
        if self._thread is None:
            thread = threading.Thread(target=self._run, name="vcs-edge-io", daemon=True)
            thread.start()
            self._thread = thread
        self._queue.put(job)

    def drain(self, timeout: float = 10.0) -> bool:
        """Wait until every submitted job has run (True) or ``timeout`` passed."""
        if not self._threaded:
            return True
        deadline = time.monotonic() + timeout
        while self._queue.unfinished_tasks:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.002)
        return True

    def close(self, timeout: float = 10.0) -> None:
        if self._thread is not None:
            self.drain(timeout)
            self._queue.put(None)
            self._thread.join(timeout)
            self._thread = None

    def _run(self) -> None:
        while True:
            job = self._queue.get()
            try:
                if job is None:
                    return
                self._do(job)
            finally:
                self._queue.task_done()

    def _do(self, job: Callable[[], object]) -> None:
        try:
            job()
            self.done += 1
        except Exception:
            self.failures += 1
            log.exception("background write failed")


class _Pending:
    __slots__ = ("deadline", "meta", "rows", "t_end")

    def __init__(self, rows: list[Row], t_end: float, deadline: float, meta: dict[str, Any]):
        self.rows = rows
        self.t_end = t_end
        self.deadline = deadline
        self.meta = meta


class EventRecorder:
    """Keeps the pre-window ring and the events being completed. ``add`` per armed sample,
    ``trigger`` on a collision or fault, ``poll`` with the clock (ends a post-window when no
    samples come, e.g. on input loss)."""

    def __init__(
        self,
        directory: Path,
        *,
        n_joints: int,
        pre_s: float,
        post_s: float,
        max_mb: float,
        base_meta: dict[str, Any],
        worker: IoWorker,
        on_written: Callable[[Path, dict[str, Any]], None] | None = None,
    ) -> None:
        self.dir = Path(directory)
        self.n_joints = n_joints
        self.pre_s = pre_s
        self.post_s = post_s
        self.max_bytes = int(max_mb * 1024 * 1024)
        self.base_meta = base_meta
        self.worker = worker
        self.on_written = on_written
        # Bounded in rows (and so in bytes: a row holds 10 values per joint, at most 12 joints)
        # whatever the sample times do; the horizon runs on the placed time.
        self.max_rows = math.ceil(pre_s * MAX_RATE_HZ) + 1
        self._ring: deque[Row] = deque(maxlen=self.max_rows)
        self._placed: deque[float] = deque(maxlen=self.max_rows)
        self._pending: list[_Pending] = []
        self._pack = struct.Struct(f"{len(FLOAT_FIELDS) * n_joints}d").pack
        self._seq = 0
        self.written = 0
        self.deleted = 0

    def add(self, step: Step, daemon_state: int) -> None:
        d = step.decision
        if d is None:
            return
        sample = step.sample
        values = self._pack(
            *sample.measured,
            *sample.feedforward,
            *d.residue,
            *d.s_coll,
            *d.s_ident,
            *d.m_err,
            *d.coll_bias,
        )
        row = (sample.t, values, d.collision, d.motion, d.sensitivity, daemon_state)
        ring, placed = self._ring, self._placed
        ring.append(row)
        t = step.t
        placed.append(t)
        horizon = t - self.pre_s
        while placed and placed[0] < horizon:
            placed.popleft()
            ring.popleft()
        if self._pending:
            for p in self._pending:
                p.rows.append(row)
            self._finish(lambda p: t >= p.t_end)

    def trigger(
        self, kind: str, stamp: float, placed: float, now: float, meta: dict[str, Any]
    ) -> None:
        """Start an event at the sample stamped ``stamp`` (its placed time ``placed``, clock
        ``now``). The event's ``t`` is the stamp; the post-window ends at ``placed + post_s``."""
        self._seq += 1
        full = {**self.base_meta, **meta, "kind": kind, "t": stamp, "seq": self._seq}
        full.setdefault("wall_time", time.time())
        # The clock deadline ends the post-window if samples stop coming.
        end = placed + self.post_s
        self._pending.append(_Pending(list(self._ring), end, now + self.post_s, full))
        if self.post_s == 0:
            self._finish(lambda p: True)

    def poll(self, now: float) -> None:
        if self._pending:
            self._finish(lambda p: now >= p.deadline + 0.5)

    def flush(self) -> None:
        """Write every pending event now (shutdown)."""
        self._finish(lambda p: True)

    def _finish(self, done: Callable[[_Pending], bool]) -> None:
        keep = []
        for p in self._pending:
            if done(p):
                self.worker.submit(functools.partial(self._write, p.rows, p.meta))
            else:
                keep.append(p)
        self._pending = keep

    # --- in the worker thread -------------------------------------------------------------

    def _write(self, rows: list[Row], meta: dict[str, Any]) -> Path:
        import numpy as np

        arrays = event_arrays(rows, self.n_joints)

        wall = float(meta["wall_time"])
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(wall)) + f"{wall % 1:.3f}"[1:] + "Z"
        name = f"{stamp}-{meta['seq']:04d}-{meta['kind']}{SUFFIX}"
        meta = {**meta, "samples": len(rows), "file": name}
        buf = io.BytesIO()
        np.savez_compressed(buf, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        path = self.dir / name
        atomic_write(path, buf.getvalue())
        self.written += 1
        log.info("event %s written (%d samples)", name, len(rows))
        self.deleted += enforce_retention(self.dir, self.max_bytes)
        if self.on_written is not None:
            try:  # the file is written: a failing hook must not count as a failed write
                self.on_written(path, meta)
            except Exception:
                log.exception("event hook failed for %s", name)
        return path


def enforce_retention(directory: Path, max_bytes: int) -> int:
    """Delete the oldest event files until the total is ≤ ``max_bytes``; the count deleted."""
    files = event_files(directory)
    sizes = []
    for p in files:
        try:
            sizes.append(p.stat().st_size)
        except FileNotFoundError:
            sizes.append(0)
    total = sum(sizes)
    deleted = 0
    for p, size in zip(files, sizes, strict=True):
        if total <= max_bytes:
            break
        try:
            os.unlink(p)
            deleted += 1
        except FileNotFoundError:
            pass
        total -= size
    return deleted
