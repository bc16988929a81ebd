"""The files of command authentication (vcs_edge/frames/secoc.py has the rule itself): the key,
in a file only its owner can read, and the last accepted freshness value, in the state
directory."""

from __future__ import annotations

import contextlib
import json
import os
import stat
from pathlib import Path

from vcs_edge.errors import ConfigError
from vcs_edge.fileio import atomic_write
from vcs_edge.frames.secoc import FRESHNESS_MODULUS

MIN_KEY_BYTES = 16


def load_key(path: Path, *, key: str) -> bytes:
    """The key from ``path``: hexadecimal text (at least 16 bytes), in a file only its owner
    (root or the daemon's user) can read."""
    try:
        st = path.stat()
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the command key file {path}: {exc}", key=key) from None
    if stat.S_IMODE(st.st_mode) & 0o077:
        raise ConfigError(
            f"the command key file {path} can be read by others (mode "
            f"{stat.S_IMODE(st.st_mode):04o}); expected 0600 or 0400 (chmod 600 {path})",
            key=key,
        )
    if st.st_uid not in (0, os.geteuid()):
        raise ConfigError(
            f"the command key file {path} belongs to uid {st.st_uid}; expected root or the "
            "daemon's user",
            key=key,
        )
    try:
        raw = bytes.fromhex(text)
    except ValueError:
        raise ConfigError(
            f"the command key file {path} must hold the key as hexadecimal text", key=key
        ) from None
    if len(raw) < MIN_KEY_BYTES:
        raise ConfigError(
            f"the command key in {path} has {len(raw)} bytes; expected at least {MIN_KEY_BYTES}"
            " (openssl rand -hex 32)",
            key=key,
        )
    return raw


class FreshnessFile:
    """The last accepted freshness value, kept in the state directory (written atomically on
    every accepted command: commands are rare). A missing file is 0 (no command yet); an
    unreadable one is moved aside and also starts from 0, with the error returned for the
    log: a robot must start protected even then. Commands signed before can then be replayed
    once each until the PLC's count passes theirs; a replayed MUTE is bounded by the mute
    budget, and the error is logged and counted (``freshness_corrupt``)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def load(self, *, move_aside: bool = True) -> tuple[int, str | None]:
        """(the value, the error if the file was unreadable); ``move_aside=False`` leaves a
        corrupt file where it is (a reader that is not the daemon)."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return 0, None
        except OSError as exc:
            return 0, f"cannot read {self.path}: {exc}"
        try:
            data = json.loads(text)
            value = data["freshness"]
            if type(value) is not int or not 0 <= value < FRESHNESS_MODULUS:
                raise ValueError(f"freshness {value!r}")
        except (ValueError, KeyError, TypeError, RecursionError) as exc:
            if not move_aside:
                return 0, f"{self.path} is corrupt ({exc})"
            aside = self.path.with_suffix(self.path.suffix + ".corrupt")
            with contextlib.suppress(OSError):
                self.path.replace(aside)
            return 0, f"{self.path} is corrupt ({exc}); moved to {aside.name}, starting from 0"
        return value, None

    def save(self, value: int) -> None:
        atomic_write(self.path, (json.dumps({"freshness": value}) + "\n").encode())



def freshness_file(state_dir: Path) -> FreshnessFile:
    """The daemon's freshness file in its state directory (``vcs-edge command`` reads it)."""
    return FreshnessFile(Path(state_dir) / "command-freshness.json")


__all__ = ["MIN_KEY_BYTES", "FreshnessFile", "freshness_file", "load_key"]
