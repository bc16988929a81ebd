"""Builds the detector's hot path with mypyc where a C compiler is present (issue 14).

The compiled modules are listed once, in vcs_edge/_build.py (COMPILED). Without mypyc, a C
compiler or Python's headers, or with VCS_EDGE_PURE_PYTHON=1, the package installs as pure
Python and says so (``vcs-edge --version``). vcs_edge/_compiled_sources.json records the
SHA-256 of each compiled source, so that an edited checkout falls back to its source instead of
running a stale build, or why nothing was compiled.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import os
import shutil
import sys
import sysconfig
from pathlib import Path
from types import ModuleType

from setuptools import setup

HERE = Path(__file__).resolve().parent


def _build_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("_vcs_edge_build", HERE / "vcs_edge/_build.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _why_not(b: ModuleType) -> str | None:
    """Why the build stays pure Python, or None to compile."""
    if os.environ.get(b.PURE_ENV, "") == "1":
        return f"{b.PURE_ENV}=1"
    if importlib.util.find_spec("mypyc") is None:
        return "mypyc is not installed"
    cc = (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        return f"no C compiler ({cc})"
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").exists():
        return "no Python.h (install the python3-dev package)"
    return None


def _mypycify(b: ModuleType) -> tuple[list[object], str | None]:
    """mypyc's extensions, or none and why. mypyc type-checks what the compiled modules import
    in pip's build environment, where the stubs of the dev extra are missing: an ignore that the
    dev checker needs may be unused there (mypy itself, in CI, warns of truly unused ones). Its
    own cache under build/ keeps a developer's .mypy_cache out of the build."""
    from mypyc.build import mypycify

    # Relative paths: mypyc names the modules after them.
    sources = [str(b.source_path(m).relative_to(HERE)) for m in b.COMPILED]
    flags = ["--no-warn-unused-ignores", "--cache-dir", str(HERE / "build" / "mypyc-cache")]
    try:
        return list(mypycify([*flags, *sources], opt_level="3", group_name=b.GROUP)), None
    except (Exception, SystemExit) as exc:  # mypyc exits on a type error
        return [], f"mypyc failed ({type(exc).__name__}: {exc})"


BUILD_COMMANDS = {"build", "build_ext", "bdist_wheel", "editable_wheel", "develop", "install"}
"""The setup.py commands that compile; metadata queries (egg_info, dist_info, sdist) do not."""


def _current(b: ModuleType, manifest: Path) -> bool:
    """Whether the extensions beside the sources were built from exactly these sources and this
    setup.py, so that compiling again would make the same files: the README's line 2 after its
    line 1, or a second ``pip install -e``. The digests are the ones the package checks at import
    time (``_build.decide``); a changed source, a missing extension or another interpreter's
    suffix compiles again."""
    compiled, _ = b.decide(manifest, os.environ)
    if not compiled:
        return False
    record = json.loads(manifest.read_text(encoding="utf-8"))
    if record.get("setup") != b.source_digest(Path(__file__).resolve()):
        return False
    package, _, name = b.GROUP.rpartition(".")
    group_dir = HERE.joinpath(*package.split("."))
    return any(
        (group_dir / f"{name}__mypyc{suffix}").exists()
        for suffix in importlib.machinery.EXTENSION_SUFFIXES
    )


def ext_modules() -> list[object]:
    if not BUILD_COMMANDS.intersection(sys.argv[1:]):
        return []
    b = _build_module()
    manifest = HERE / "vcs_edge" / b.MANIFEST
    extensions: list[object] = []
    why = _why_not(b)
    if why is None and _current(b, manifest):
        print("vcs-edge: the compiled hot path is current (same sources): kept", file=sys.stderr)
        return []
    if why is None:
        extensions, why = _mypycify(b)
    record: dict[str, object]
    if why is None:
        record = {
            "sources": {m: b.source_digest(b.source_path(m)) for m in b.COMPILED},
            "setup": b.source_digest(Path(__file__).resolve()),
        }
        print("vcs-edge: compiling the hot path with mypyc", file=sys.stderr)
    else:
        record = {"why": why}
        print(f"vcs-edge: pure-Python build: {why}", file=sys.stderr)
    manifest.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return list(extensions)


setup(ext_modules=ext_modules())
