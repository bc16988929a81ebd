"""The tests' reading of a generated markdown table: a row's cells as GitHub renders them, so a
``|`` a generator left unescaped in a cell shows as one cell too many."""

from __future__ import annotations

import re


def cells(row: str) -> list[str]:
    """The cells of table row ``| a | b \\| c |``: split at each ``|`` not escaped by ``\\``
    (GitHub does so in code spans too)."""
    inner = row.strip()
    assert inner.startswith("|") and inner.endswith("|") and not inner.endswith("\\|"), row
    return [c.strip() for c in re.split(r"(?<!\\)\|", inner[1:-1])]


def assert_well_formed(table: str) -> None:
    """Every row of ``table`` has as many cells as its header."""
    header, *rows = [line for line in table.splitlines() if line.strip()]
    width = len(cells(header))
    for row in rows:
        assert len(cells(row)) == width, f"a '|' not escaped as '\\|' in: {row}"
