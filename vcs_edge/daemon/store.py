"""Atomic per-profile state of the learned sensitivity (``STATE_DIR/profile-N.json``).

Each file holds the detector's :class:`~vcs_edge.detector.DetectorState` (Coll_bias, Coll_ident,
adaptation time per joint) and the config hash it was learned with. Writes are atomic: a temp
file in the same directory, fsync, rename, fsync of the directory. Loading never raises:

* a file that does not parse, or breaks the schema, is moved aside as ``*.corrupt`` and the
  profile starts from Coll_bias0. The schema is strict, since a state file decides how blind
  the monitor is: at most :data:`MAX_FILE_BYTES`, JSON nested as saved (deeper nesting is a
  parse error, not a crash), no coercion (``DetectorState.from_dict``), and every bias value
  (Coll_bias, Coll_bias0, target, Coll_ident) at most ``state.coll_bias_max_a``: a file with
  ``coll_bias: 1000`` would otherwise load and a 30 A collision would not stop the robot;
* a file of another config (hash differs) is moved aside as ``*.<hash>.stale`` (kept, not
  loaded);
* a state saved during a learning (``learning_interrupted``) holds the state applied before that
  learning: it is loaded, and the interruption is reported (the learning is not resumed).

``daemon.json`` holds the active profile.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vcs_edge import __version__
from vcs_edge.detector import DetectorState
from vcs_edge.fileio import atomic_write

log = logging.getLogger(__name__)

FORMAT = 1
#: A 12-joint profile file is about 4 kB; anything much larger is not one of ours, and is not
#: read into memory.
MAX_FILE_BYTES = 256 * 1024
#: The fields of a joint's bias block bounded by ``state.coll_bias_max_a`` (all in A).
BIAS_FIELDS = ("coll_bias", "coll0", "target", "coll_ident")


@dataclass(frozen=True, slots=True)
class Commissioning:
    """A profile's first learning, kept as the reference of the wear alert (docs/daemon.md)."""

    coll_ident: tuple[float, ...]
    """Coll_ident per joint (A) when the profile first finished a learning."""
    bias_generation: int
    wall_time: float


@dataclass
class LoadReport:
    states: dict[int, DetectorState] = field(default_factory=dict)
    active_profile: int = 0
    interrupted: list[int] = field(default_factory=list)
    corrupt: list[Path] = field(default_factory=list)
    stale: list[Path] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


def _move_aside(path: Path, suffix: str) -> Path:
    target = path.with_name(path.name + suffix)
    n = 1
    while target.exists():
        target = path.with_name(f"{path.name}{suffix}.{n}")
        n += 1
    os.replace(path, target)
    return target


def _read_json(path: Path) -> Any:
    """The file's JSON, bounded in size; a nesting too deep for the parser is a ValueError."""
    with path.open("rb") as f:
        raw = f.read(MAX_FILE_BYTES + 1)
    if len(raw) > MAX_FILE_BYTES:
        raise ValueError(f"larger than {MAX_FILE_BYTES} bytes: not a state file")
    try:
        return json.loads(raw)
    except RecursionError:
        raise ValueError("JSON nested too deep") from None


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def bias_beyond(state: DetectorState, limit: float) -> str | None:
    """The first bias value of ``state`` above ``limit`` A, described, or None."""
    for block, joints in (("level", state.joints), ("change", state.change)):
        for j, joint in enumerate(joints):
            for name in BIAS_FIELDS:
                value = getattr(joint, name)
                if value > limit:
                    return (
                        f"joint {j + 1} {name} = {value:g} A ({block} test) is above "
                        f"state.coll_bias_max_a = {limit:g} A"
                    )
    return None


class StateStore:
    def __init__(
        self, directory: Path, config_hash: str, n_joints: int, coll_bias_max_a: float
    ) -> None:
        self.dir = Path(directory)
        self.config_hash = config_hash
        self.n_joints = n_joints
        self.coll_bias_max_a = coll_bias_max_a
        self.saves = 0
        self.failures = 0

    def profile_path(self, profile: int) -> Path:
        return self.dir / f"profile-{profile}.json"

    @property
    def daemon_path(self) -> Path:
        return self.dir / "daemon.json"

    # --- save ------------------------------------------------------------------------------

    def save(self, profile: int, state: DetectorState, wall_time: float) -> bool:
        beyond = bias_beyond(state, self.coll_bias_max_a)
        if beyond is not None:  # saved all the same: the file says what the detector applies
            log.error(
                "profile %d: learned %s; the next start will reject this state file and "
                "start the profile from Coll_bias0 (raise the bound if the value is right)",
                profile,
                beyond,
            )
        doc = {
            "format": FORMAT,
            "version": __version__,
            "config_hash": self.config_hash,
            "n_joints": self.n_joints,
            "profile": profile,
            "saved_at": wall_time,
            "state": state.as_dict(),
        }
        return self._write(self.profile_path(profile), doc)

    @property
    def commissioning_path(self) -> Path:
        return self.dir / "commissioning.json"

    def save_commissioning(self, records: dict[int, Commissioning]) -> bool:
        doc = {
            "format": FORMAT,
            "config_hash": self.config_hash,
            "n_joints": self.n_joints,
            "profiles": {
                str(p): {
                    "coll_ident": list(c.coll_ident),
                    "bias_generation": c.bias_generation,
                    "wall_time": c.wall_time,
                }
                for p, c in sorted(records.items())
            },
        }
        return self._write(self.commissioning_path, doc)

    def load_commissioning(self, n_profiles: int) -> dict[int, Commissioning]:
        """The commissioning references; a file that breaks the schema is moved aside
        (``.corrupt``), one of another config (``.<hash>.stale``): the next learning of each
        profile is its new reference."""
        path = self.commissioning_path
        if not path.exists():
            return {}
        try:
            doc = _read_json(path)
            if not isinstance(doc, dict) or doc.get("format") != FORMAT:
                raise ValueError("not a vcs-edge commissioning file")
            if doc.get("config_hash") != self.config_hash:
                moved = _move_aside(path, f".{str(doc.get('config_hash'))[:16]}.stale")
                log.warning("commissioning references of another config kept as %s", moved.name)
                return {}
            out: dict[int, Commissioning] = {}
            profiles = doc["profiles"]
            if not isinstance(profiles, dict):
                raise ValueError("profiles is not an object")
            for key, rec in profiles.items():
                profile = int(key)
                values = rec["coll_ident"]
                if not 0 <= profile < n_profiles or not isinstance(values, list):
                    raise ValueError(f"profile {key!r}")
                if len(values) != self.n_joints or not all(
                    isinstance(x, int | float)
                    and not isinstance(x, bool)
                    and 0.0 <= x <= self.coll_bias_max_a
                    for x in values
                ):
                    raise ValueError(f"profile {key}: coll_ident {values!r}")
                generation, wall = rec["bias_generation"], rec["wall_time"]
                if not _is_int(generation) or not isinstance(wall, int | float):
                    raise ValueError(f"profile {key}: bias_generation or wall_time")
                out[profile] = Commissioning(tuple(map(float, values)), generation, float(wall))
            return out
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            with contextlib.suppress(OSError):
                moved = _move_aside(path, ".corrupt")
                log.error("corrupt %s (%s); moved to %s", path, exc, moved.name)
            return {}

    def save_active(self, profile: int) -> bool:
        return self._write(self.daemon_path, {"format": FORMAT, "active_profile": profile})

    def _write(self, path: Path, doc: dict[str, Any]) -> bool:
        try:
            atomic_write(path, (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())
        except OSError as exc:
            self.failures += 1
            log.error("cannot write state file %s: %s", path, exc)
            return False
        self.saves += 1
        return True

    # --- load ------------------------------------------------------------------------------

    def load(self, n_profiles: int) -> LoadReport:
        report = LoadReport()
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            report.errors.append(f"state directory {self.dir}: {exc}")
            log.error("state directory %s unusable: %s; starting from Coll_bias0", self.dir, exc)
            return report
        for profile in range(n_profiles):
            path = self.profile_path(profile)
            if path.exists():
                self._load_profile(path, profile, report)
        report.active_profile = self._load_active(n_profiles, report)
        return report

    def _load_profile(self, path: Path, profile: int, report: LoadReport) -> None:
        try:
            doc = _read_json(path)
            if not isinstance(doc, dict) or not _is_int(doc.get("format")):
                raise ValueError("not a vcs-edge state file")
            if doc["format"] != FORMAT:
                raise ValueError(f"format {doc['format']}, expected {FORMAT}")
            if doc.get("config_hash") != self.config_hash:
                old = str(doc.get("config_hash"))[:16]
                moved = _move_aside(path, f".{old}.stale")
                report.stale.append(moved)
                log.warning(
                    "state of profile %d was learned with another config (hash %s, now %s); "
                    "kept as %s, starting from Coll_bias0",
                    profile,
                    old,
                    self.config_hash,
                    moved.name,
                )
                return
            if not (_is_int(doc.get("n_joints")) and _is_int(doc.get("profile"))):
                raise ValueError("n_joints and profile must be integers")
            state = DetectorState.from_dict(doc["state"])
            if len(state.joints) != self.n_joints or doc["n_joints"] != self.n_joints:
                raise ValueError(f"{len(state.joints)} joints, the robot has {self.n_joints}")
            if state.change and len(state.change) != self.n_joints:
                raise ValueError(f"{len(state.change)} change-test joints, not {self.n_joints}")
            if doc["profile"] != profile:
                raise ValueError(f"holds profile {doc['profile']}, not {profile}")
            beyond = bias_beyond(state, self.coll_bias_max_a)
            if beyond is not None:
                raise ValueError(beyond)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            try:
                moved = _move_aside(path, ".corrupt")
            except OSError as exc2:
                report.errors.append(f"{path}: {exc2}")
                log.error("corrupt state file %s cannot be moved aside: %s", path, exc2)
                return
            report.corrupt.append(moved)
            log.error(
                "corrupt state file %s (%s); moved to %s, profile %d starts from Coll_bias0",
                path,
                exc,
                moved.name,
                profile,
            )
            return
        if state.learning_interrupted:
            report.interrupted.append(profile)
            log.warning(
                "profile %d: a learning phase was cut off (crash or stop); it is not resumed, "
                "the state applied before it is loaded",
                profile,
            )
        report.states[profile] = state

    def _load_active(self, n_profiles: int, report: LoadReport) -> int:
        path = self.daemon_path
        if not path.exists():
            return 0
        try:
            doc = _read_json(path)
            if not isinstance(doc, dict):
                raise ValueError("not an object")
            profile = doc["active_profile"]
            if not isinstance(profile, int) or isinstance(profile, bool):
                raise ValueError(f"active_profile {profile!r} is not an integer")
            if not 0 <= profile < n_profiles:
                raise ValueError(f"active_profile {profile} out of range")
            return profile
        except (OSError, ValueError, KeyError, TypeError) as exc:
            with contextlib.suppress(OSError):
                report.corrupt.append(_move_aside(path, ".corrupt"))
            log.error("corrupt %s (%s); profile 0 is active", path, exc)
            return 0
