"""Shared fixtures: the two shipped DBCs, codecs and protocol objects built from them."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest
from cantools.database.can import Database, Signal

from vcs_edge.frames import Codec, CodecSpec, Protocol, SignalRef, default_spec, load_database

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
DEFAULT_DBC = CONFIGS / "vcs_edge.dbc"
CIA402_DBC = CONFIGS / "cia402_example.dbc"

# Rated currents 0x6075 of the six example drives, in amperes.
CIA_RATED_A = (12.5, 12.5, 8.0, 4.2, 2.7, 2.7)


def cia402_spec(
    rated: tuple[float, ...] = CIA_RATED_A, signs: tuple[int, ...] | None = None
) -> CodecSpec:
    signs = signs or (1,) * len(rated)
    return CodecSpec(
        measured=tuple(
            SignalRef(f"Drive{j + 1}_TPDO1", "CurrentActual", s * r / 1000)
            for j, (r, s) in enumerate(zip(rated, signs, strict=True))
        ),
        feedforward=tuple(
            SignalRef(f"Drive{j + 1}_RPDO2", "TorqueOffset", s * r / 1000)
            for j, (r, s) in enumerate(zip(rated, signs, strict=True))
        ),
        armed=SignalRef("Controller_State", "Armed"),
        cycle_start=SignalRef("Controller_State", "CycleStart"),
    )


DBC_HEAD = 'VERSION ""\nNS_ :\nBS_:\nBU_: RC VCS\n'
"""The lines before the messages of a small test DBC (nodes RC, the controller, and VCS)."""


SHIPPED_MESSAGES = [
    pytest.param(m, id=f"{path.stem}:{m.name}")
    for path in (DEFAULT_DBC, CIA402_DBC)
    for m in load_database(path).messages
]
"""Every message of both shipped DBCs, one test parameter each."""


def raw_range(signal: Signal) -> tuple[int, int]:
    """The raw integers a signal's bits hold (two's complement when signed)."""
    if signal.is_signed:
        return -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    return 0, (1 << signal.length) - 1


def dbc_from_text(text: str) -> Database:
    """A DBC variant for a test (e.g. the default DBC with one line changed)."""
    db = cantools.database.load_string(text, database_format="dbc")
    assert isinstance(db, Database)
    return db


@pytest.fixture(scope="session")
def db() -> Database:
    return load_database(DEFAULT_DBC)


@pytest.fixture(scope="session")
def cia_db() -> Database:
    return load_database(CIA402_DBC)


@pytest.fixture(scope="session")
def codec6(db: Database) -> Codec:
    return Codec(db, default_spec(6))


@pytest.fixture(scope="session")
def protocol(db: Database) -> Protocol:
    return Protocol(db)


def passes(filters: list[dict[str, int | bool]], fid: int, ext: bool) -> bool:
    """python-can's rule (BusABC._matches_filters), written out for the test."""
    return any(
        f["extended"] is ext and (int(f["can_id"]) ^ fid) & int(f["can_mask"]) == 0
        for f in filters
    )
