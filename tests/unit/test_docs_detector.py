"""docs/detector.md's parameter table says what the code does: every field, every default."""

from __future__ import annotations

import math
import re
from pathlib import Path

from vcs_edge.detector import DEFAULT, DetectorParams

DOC = Path(__file__).resolve().parents[2] / "docs" / "detector.md"


def _table() -> dict[str, str]:
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## Parameters", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([a-z0-9_]+)` \| ([^|]+) \|", section, flags=re.M)
    return {name: value.strip() for name, value in rows}


def _parse(text: str) -> object:
    if text in ("true", "false"):
        return text == "true"
    if text == "null":
        return None
    if text == "inf":
        return math.inf
    try:
        return float(text)
    except ValueError:
        return text


def test_every_parameter_is_documented_once_with_its_default() -> None:
    table = _table()
    assert set(table) == set(DetectorParams.field_names())
    for name, documented in table.items():
        value = getattr(DEFAULT, name)
        value = getattr(value, "value", value)  # enums are documented by their value
        assert _parse(documented) == value, (name, documented, value)
