"""Replay's ``--state FILE``: the learned sensitivity, loaded before and written after a run.

The file is ``DetectorState.as_dict()`` as JSON; a daemon profile file (the state under a
``state`` key, see docs/daemon.md) is read too, so a replay can start from what a robot learned.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from vcs_edge.detector import Detector, DetectorState
from vcs_edge.errors import InputError
from vcs_edge.fileio import atomic_write


def load_state_file(path: str | None, detector: Detector) -> None:
    """Restore the detector from ``path`` if it exists; an unreadable file is an InputError."""
    if not path or not os.path.exists(path):
        return
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        if isinstance(doc, dict) and "state" in doc and "joints" not in doc:
            doc = doc["state"]  # a daemon profile file
        detector.restore_state(DetectorState.from_dict(doc))
    except RecursionError:
        raise InputError("not a valid state file: JSON nested too deep", path=path) from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"not a valid state file: {exc}", path=path) from None


def save_state_file(path: str, state: DetectorState) -> None:
    """Write the state atomically (temp file, fsync, rename)."""
    atomic_write(Path(path), (json.dumps(state.as_dict(), indent=1) + "\n").encode())
