"""The key tables of docs/configuration.md, drawn from the declarations (schema.py).

``python -m vcs_edge.config.doc docs/configuration.md`` rewrites the tables in place;
tests/unit/test_docs_config.py fails when the page and the declarations differ.
"""

from __future__ import annotations

import re
import sys
from enum import Enum
from pathlib import Path

from vcs_edge.config.schema import SECTIONS, section_specs
from vcs_edge.values import Spec

HEADER = "| key | type | default | meaning |\n| --- | --- | --- | --- |\n"


def table(section: str) -> str:
    """The markdown table of one section's keys."""
    rows = (
        f"| `{s.yaml}` | {_type(s)} | {_default(s)} | {s.rule.doc} |\n"
        for s in section_specs(section)
    )
    return HEADER + "".join(rows)


def _type(s: Spec) -> str:
    r = s.rule
    if r.doc_type:
        return r.doc_type
    if isinstance(s.kind, type) and issubclass(s.kind, Enum):
        return " \\| ".join(f"`{m.value}`" for m in s.kind)
    if s.kind is bool:
        return "bool"
    if s.kind is int:
        lo = r.ge if r.ge is not None else None
        if lo is not None and r.le is not None:
            return f"int {int(lo)}..{int(r.le)}"
        return f"int ≥ {int(lo)}" if lo is not None else "int"
    if s.kind is float:
        unit = r.unit or "number"
        if r.ge is not None and r.le is not None:
            return f"{unit} {r.ge:g}..{r.le:g}"
        if r.gt is not None and r.le is not None:
            return f"{unit} > {r.gt:g}, ≤ {r.le:g}"
        if r.gt is not None:
            return f"{unit} > {r.gt:g}"
        if r.ge is not None:
            return f"{unit} ≥ {r.ge:g}"
        return unit
    return "string"


def _default(s: Spec) -> str:
    v = s.default
    if s.rule.doc_default:
        return s.rule.doc_default
    if s.required:
        return "required"
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, Enum):
        return f"`{v.value}`"
    if isinstance(v, str):
        return f"`{v}`"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def update(text: str) -> str:
    """``text`` (the page) with the first table under each ``## `section``` heading redrawn."""
    for section in SECTIONS:
        pattern = re.compile(
            rf"(^## `{section}`[^\n]*\n(?:(?!\| key)[^\n]*\n)*?)\| key \|[^\n]*\n(?:\|[^\n]*\n)+",
            re.M,
        )
        m = pattern.search(text)
        if m is None:
            raise ValueError(f"no table under a '## `{section}`' heading")
        text = text[: m.end(1)] + table(section) + text[m.end() :]
    return text


if __name__ == "__main__":
    page = Path(sys.argv[1])
    page.write_text(update(page.read_text(encoding="utf-8")), encoding="utf-8")
