"""One validation path: whatever ``vcs-edge run`` rejects from a config, ``check-config`` rejects
first, with the same file:line: key message (and what ``run`` accepts, ``check-config`` passes).

The walk: every key of the shipped configs (those of cia402_example.yaml that ns12.yaml does not
have) is set, one at a time, to each of a few wrong values for its kind (null, a string, a
negative number, a huge number, a list of the wrong length, a mapping), and every mapping gets an
unknown key; ``run`` is the real command with ``can.Bus`` replaced by a sentinel that marks "the
config was accepted, the bus would open now". The DBC is parsed once (the walk does not change it).
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from vcs_edge.cli import main

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
LIST3 = [1.0, 1.0, 1.0]


def _bad_values(value: Any) -> tuple[Any, ...]:
    """Wrong values for a key whose good value is ``value``."""
    if isinstance(value, bool):
        return ("zz", 1)
    if isinstance(value, (int, float)):
        return (None, "zz", -1, 10**7, LIST3)
    if isinstance(value, str):
        return (None, "zz", 5, LIST3)
    if isinstance(value, list):
        return ("zz", LIST3, {"x": 1})
    return (None, "zz")


class _BusWouldOpen(BaseException):
    """``run`` got as far as opening the bus: it accepted the config."""


def _leaves(doc: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    if isinstance(doc, dict):
        yield path  # the mapping itself: an unknown key goes in
        for k, v in doc.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _leaves(v, (*path, i))
        yield path
    else:
        yield path


def _cases() -> Iterator[Any]:
    seen: set[tuple[Any, ...]] = set()
    for name in ("ns12.yaml", "cia402_example.yaml"):
        doc = yaml.safe_load((CONFIGS / name).read_text())
        for path in _leaves(doc):
            if path in seen:
                continue
            seen.add(path)
            node = doc
            for k in path:
                node = node[k]
            label = ".".join(map(str, path)) or "(top)"
            if isinstance(node, dict):
                yield pytest.param(name, path, "__unknown__", id=f"{name}:{label}+bogus")
                continue
            for k, bad in enumerate(_bad_values(node)):
                yield pytest.param(name, path, bad, id=f"{name}:{label}={k}")
    # the two of issue 11, by hand
    yield pytest.param("ns12.yaml", ("bus", "interface"), "sockecan", id="interface-typo")
    yield pytest.param(
        "ns12.yaml", ("detector", "coll_bias0_a"), [1.0, 1.0, 1.0], id="bias-for-3-joints"
    )


def _mutate(name: str, path: tuple[Any, ...], bad: Any, tmp_path: Path) -> Path:
    doc = yaml.safe_load((CONFIGS / name).read_text())
    doc = copy.deepcopy(doc)
    doc["dbc"] = str(CONFIGS / doc["dbc"])
    if path == ("dbc",) and bad is not None:
        bad = str(tmp_path / "missing.dbc") if bad == "zz" else bad
    node = doc
    for k in path[:-1]:
        node = node[k]
    if bad == "__unknown__":
        target = node[path[-1]] if path else doc
        target["bogus_key"] = 1
    elif path:
        node[path[-1]] = bad
    out = tmp_path / "robot.yaml"
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def _run_outcome(config: Path, monkeypatch, capsys) -> tuple[int | None, str]:
    def bus(*args: Any, **kwargs: Any) -> Any:
        raise _BusWouldOpen

    monkeypatch.setattr(can, "Bus", bus)
    try:
        rc: int | None = main(["run", "--config", str(config)])
    except _BusWouldOpen:
        rc = None
    return rc, capsys.readouterr().err.strip()


@pytest.fixture(scope="module")
def parser() -> Any:
    from vcs_edge import cli

    built = cli._build_parser()
    return lambda: built


@pytest.fixture(scope="module")
def parsed_dbc() -> Any:
    from vcs_edge.frames import spec

    cache: dict[Path, Any] = {}
    original = spec.load_database

    def load(path: Path) -> Any:
        if path not in cache:
            cache[path] = original(path)
        return cache[path]

    return load


@pytest.mark.parametrize(("name", "path", "bad"), list(_cases()))
def test_check_config_rejects_what_run_rejects(
    name, path, bad, tmp_path, monkeypatch, capsys, parsed_dbc, parser
):
    monkeypatch.setattr("vcs_edge.config.loader.load_database", parsed_dbc)
    monkeypatch.setattr("vcs_edge.cli._build_parser", parser)
    config = _mutate(name, path, bad, tmp_path)
    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path / "state"))
    run_rc, run_err = _run_outcome(config, monkeypatch, capsys)
    check_rc = main(["check-config", str(config)])
    check = capsys.readouterr()
    if run_rc is None:
        assert check_rc == 0, f"run accepts it, check-config says: {check.err}"
        return
    assert run_rc == 2, run_err  # a config mistake is a usage error, never 1 or 3
    assert check_rc == 2, f"check-config passed what run rejects: {run_err}"
    message = run_err.removeprefix("vcs-edge run: error: ")
    assert check.err.strip() == message
    assert len(message.splitlines()) == 1
    assert message.startswith(f"{config}:"), message  # names the file (and the line)


def test_the_walk_meets_both_kinds_of_error(tmp_path, monkeypatch, capsys):
    """The walk is not vacuous: it finds configs run rejects at load time and at build time."""
    rejected = 0
    for name, path, bad in [
        ("ns12.yaml", ("detector", "coll_bias0_a"), [1.0, 1.0, 1.0]),
        ("ns12.yaml", ("bus", "interface"), "sockecan"),
        ("ns12.yaml", ("robot", "joints"), 10**7),
    ]:
        rc, err = _run_outcome(_mutate(name, path, bad, tmp_path), monkeypatch, capsys)
        rejected += rc == 2
        assert ":" in err
    assert rejected == 3
