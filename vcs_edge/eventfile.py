"""The event file: its format and readers, shared by the daemon's writer
(:mod:`vcs_edge.daemon.events`), ``vcs-edge plot`` and ``vcs-edge events``.

Format (``EVENTS_DIR/<UTC time>-<seq>-<kind>.npz``, numpy's compressed npz):

* ``meta``: a 0-d string array holding one JSON object (see :func:`read_meta`; docs/daemon.md);
* ``t`` (N,) sample times, s; ``measured`` (I), ``feedforward`` (I_DM), ``residue`` (R),
  ``s_coll``, ``s_ident``, ``m_err``, ``coll_bias`` (N, n) in A; ``collision`` (N, n) bool;
  ``motion`` (N, n) int8 (MotionState values); ``sensitivity`` (N,) int8;
  ``daemon_state`` (N,) int8 (DaemonState values).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

SUFFIX = ".npz"

FLOAT_FIELDS = ("measured", "feedforward", "residue", "s_coll", "s_ident", "m_err", "coll_bias")
"""The event file's float arrays, (N, n) each; the writer packs a row's floats in this order."""

Row = tuple[Any, ...]
"""One recorded sample, as the daemon's recorder builds it on the per-sample path
(``EventRecorder.add``): ``(t, values, collision, motion, sensitivity, daemon_state)``, where
``values`` packs the per-joint floats of :data:`FLOAT_FIELDS` in that order as native doubles
(``struct``, 8 bytes a value; a quarter of the time ``array('d')`` takes to fill): the
pre-window holds 2 s of samples at any rate the bus carries, and boxed floats would take about
five times the memory."""


def event_arrays(rows: list[Row], n_joints: int) -> dict[str, Any]:
    """The event file's arrays from its rows: the one place the format is built."""
    import numpy as np

    shape = (len(rows), n_joints)
    values = np.frombuffer(b"".join([r[1] for r in rows]), dtype=float).reshape(
        len(rows), len(FLOAT_FIELDS), n_joints
    )
    arrays: dict[str, Any] = {
        field: np.ascontiguousarray(values[:, k, :]) for k, field in enumerate(FLOAT_FIELDS)
    }
    arrays["t"] = np.array([r[0] for r in rows], dtype=float)
    arrays["collision"] = np.array([r[2] for r in rows], dtype=bool).reshape(shape)
    arrays["motion"] = np.array([[m.value for m in r[3]] for r in rows], dtype=np.int8).reshape(
        shape
    )
    arrays["sensitivity"] = np.array([r[4].value for r in rows], dtype=np.int8)
    arrays["daemon_state"] = np.array([r[5] for r in rows], dtype=np.int8)
    return arrays


def event_files(directory: Path) -> list[Path]:
    """Event files, oldest first (names start with the UTC time)."""
    try:
        return sorted(p for p in Path(directory).iterdir() if p.name.endswith(SUFFIX))
    except FileNotFoundError:
        return []


def read_meta(path: Path) -> dict[str, Any]:
    import numpy as np

    with np.load(path, allow_pickle=False) as data:
        meta: dict[str, Any] = json.loads(str(data["meta"]))
    return meta


def read_event(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(meta, arrays)`` of one event file."""
    import numpy as np

    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k != "meta"}
        meta: dict[str, Any] = json.loads(str(data["meta"]))
    return meta, arrays


def iter_events(directory: Path) -> Iterator[tuple[Path, dict[str, Any] | None]]:
    for p in event_files(directory):
        try:
            yield p, read_meta(p)
        except Exception:  # a damaged file is listed, not fatal
            yield p, None
