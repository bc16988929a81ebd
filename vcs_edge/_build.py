"""Which build of the detector's hot path runs: compiled with mypyc, or the pure-Python source.

The compiled modules are the same source files, compiled by ``setup.py`` where a C compiler is
present (issue 14); the source is their fallback. The build is compiled only if every module's
extension is there *and* was built from the very source beside it (the SHA-256 recorded at
build time), so an edited checkout never runs a stale build. ``VCS_EDGE_PURE_PYTHON=1`` forces
the source (CI runs the detector tests both ways). Standard library only: ``setup.py`` reads
:data:`COMPILED` from this file.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType

COMPILED = (
    "vcs_edge.daemon.bus_health",
    "vcs_edge.daemon.core",
    "vcs_edge.daemon.events",
    "vcs_edge.daemon.heartbeat",
    "vcs_edge.daemon.input_watch",
    "vcs_edge.daemon.loop",
    "vcs_edge.daemon.machine",
    "vcs_edge.daemon.mute",
    "vcs_edge.daemon.profiles",
    "vcs_edge.daemon.reset_guard",
    "vcs_edge.daemon.stop_sender",
    "vcs_edge.detector.channel",
    "vcs_edge.detector.detector",
    "vcs_edge.detector.filters",
    "vcs_edge.detector.model_error",
    "vcs_edge.detector.motion",
    "vcs_edge.detector.ring",
    "vcs_edge.detector.sensitivity",
    "vcs_edge.frames.codec",
    "vcs_edge.frames.e2e",
    "vcs_edge.frames.pairing",
    "vcs_edge.frames.timebase",
    "vcs_edge.pipeline",
    "vcs_edge.replay.candump_feed",
    "vcs_edge.replay.candump_line",
)
"""The modules compiled with mypyc: the per-sample kernel and the blocks it calls, the
per-frame path (decode with its E2E check, pairing, time base, pipeline), the daemon's receive
loop with its dispatcher, state machine and the parts it calls per frame or per timer (bus
health, input watch, stop sender, heartbeat, profiles, mute, reset guard, event ring: a
saturated bus costs a quarter less CPU),
and the candump line parser and feeder of CAN-log replay. The test
tests/unit/detector/test_compiled_build.py compares both builds decision by decision, the
per-frame path included; the HIL suite runs the compiled build on SocketCAN.

mypyc checks an attribute against the type mypy narrowed it to, also after a call that changed
it (``self.x = None; self.f(); if self.x is not None: ...`` raises TypeError when ``f`` set
``x``): in these modules, read such an attribute into a local once (``BusHealth.take_fault``). And a
compiled class's methods cannot be patched: tests observe through hooks
(``Daemon.on_sample``), not by replacing methods."""

GROUP = "vcs_edge.detector._compiled"
"""mypyc's group name: its shared library is ``vcs_edge/detector/_compiled__mypyc*.so``."""

MANIFEST = "_compiled_sources.json"
"""Written by ``setup.py`` beside this file: ``{"sources": {module: SHA-256 of its source},
"setup": SHA-256 of setup.py}`` when it compiled (a second install with the same digests keeps
the extensions), ``{"why": reason}`` when it did not."""

PURE_ENV = "VCS_EDGE_PURE_PYTHON"

_PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def source_path(module: str) -> Path:
    return _PACKAGE_ROOT.joinpath(*module.split(".")).with_suffix(".py")


def source_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def has_extension(module: str) -> bool:
    stem = source_path(module).with_suffix("")
    return any(
        stem.with_name(stem.name + suffix).exists()
        for suffix in importlib.machinery.EXTENSION_SUFFIXES
    )


def decide(manifest: Path, environ: Mapping[str, str]) -> tuple[bool, str]:
    """(compiled?, why) given the build's manifest and the environment."""
    if environ.get(PURE_ENV, "") == "1":
        return False, f"{PURE_ENV}=1"
    try:
        record = json.loads(manifest.read_text(encoding="utf-8"))
        recorded = record.get("sources", {})
    except (OSError, ValueError, AttributeError):
        return False, "not compiled at install"
    if "why" in record:
        return False, f"not compiled at install: {record['why']}"
    for module in COMPILED:
        if not has_extension(module):
            return False, f"no compiled extension for {module}"
        try:
            current = source_digest(source_path(module))
        except OSError:
            current = ""
        if recorded.get(module) != current:
            return False, f"{module} changed since it was compiled: reinstall to rebuild it"
    return True, "mypyc"


class _SourceFinder(importlib.abc.MetaPathFinder):
    """Loads the compiled modules from their ``.py`` source (extensions take precedence in the
    default finder). All or none: compiled and interpreted copies of one class never mix."""

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,
        target: ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname not in COMPILED:
            return None
        return importlib.util.spec_from_file_location(fullname, source_path(fullname))


IS_COMPILED, REASON = decide(Path(__file__).with_name(MANIFEST), os.environ)


def install() -> None:
    """Make the pure-Python build effective (called by ``vcs_edge/__init__.py``)."""
    if not IS_COMPILED and not any(isinstance(f, _SourceFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _SourceFinder())


def describe() -> str:
    """One line for ``vcs-edge --version`` and the benchmarks."""
    if IS_COMPILED:
        return "hot path compiled with mypyc"
    return f"hot path in pure Python: {REASON}"
