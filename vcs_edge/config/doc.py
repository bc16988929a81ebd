"""The key tables of docs/configuration.md, drawn from the declarations (schema.py).

``python -m vcs_edge.config.doc docs/configuration.md`` rewrites the tables in place;
tests/unit/test_docs_config.py fails when the page and the declarations differ.
"""

from __future__ import annotations

import dataclasses
import re
import sys
import typing
from collections.abc import Mapping
from enum import Enum
from pathlib import Path

from vcs_edge.config.schema import (
    SECTIONS,
    JointSignals,
    SignalsDefault,
    SignalsExplicit,
    TopLevel,
    ref_specs,
    section_specs,
)
from vcs_edge.values import Spec, specs

HEADER = "| key | type | default | meaning |\n| --- | --- | --- | --- |\n"
_TABLE = re.compile(r"^\| key \|[^\n]*\n(?:\|[^\n]*\n)+", re.M)


def page_tables() -> dict[str, tuple[tuple[Spec, ...], ...]]:
    """The key tables of the page, in order, by the ``## `` heading they stand under."""
    tables: dict[str, tuple[tuple[Spec, ...], ...]] = {"Top level": (specs(TopLevel),)}
    tables.update({f"`{name}`": (section_specs(name),) for name in SECTIONS})
    tables["`signals`"] = (specs(SignalsDefault), _explicit_keys(), ref_specs(scale=True))
    return tables


def _explicit_keys() -> tuple[Spec, ...]:
    """An explicit mapping's keys, a joint's two keys under ``joints`` by their list path."""
    joints, *rest = specs(SignalsExplicit)
    per_joint = tuple(
        dataclasses.replace(s, rule=dataclasses.replace(s.rule, yaml=f"{joints.yaml}[i].{s.yaml}"))
        for s in specs(JointSignals)
    )
    return (joints, *per_joint, *rest)


def table(keys: tuple[Spec, ...]) -> str:
    """The markdown table of ``keys``."""
    rows = (
        "| " + " | ".join(_cell(c) for c in (f"`{s.yaml}`", _type(s), _default(s), s.rule.doc))
        + " |\n"
        for s in keys
    )
    return HEADER + "".join(rows)


def _cell(text: str) -> str:
    """``text`` in a table cell: a ``|`` in it (also in a code span) would end the cell."""
    return text.replace("|", "\\|")


def _type(s: Spec) -> str:
    r = s.rule
    if r.doc_type:
        return r.doc_type
    if isinstance(s.kind, type) and issubclass(s.kind, Enum):
        return " | ".join(f"`{m.value}`" for m in s.kind)
    if s.kind is bool:
        return "bool"
    if s.kind is Path:
        return "path"
    if typing.get_origin(s.kind) is Mapping:
        return "mapping"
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
        return f"{unit} ≠ 0" if r.nonzero else unit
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
    if isinstance(v, Mapping) and not v:
        return "`{}`"
    return str(v)


def update(text: str) -> str:
    """``text`` (the page) with the key tables under each heading of :func:`page_tables`
    redrawn (a heading with more or fewer tables than declared is an error)."""
    for heading, tables in page_tables().items():
        m = re.search(rf"^## {re.escape(heading)}[^\n]*\n", text, re.M)
        if m is None:
            raise ValueError(f"no '## {heading}' heading")
        end = text.find("\n## ", m.end())
        end = len(text) if end < 0 else end + 1
        body = text[m.end() : end]
        found = list(_TABLE.finditer(body))
        if len(found) != len(tables):
            raise ValueError(
                f"expected {len(tables)} key table(s) under '## {heading}', found {len(found)}"
            )
        for match, keys in reversed(list(zip(found, tables, strict=True))):
            body = body[: match.start()] + table(keys) + body[match.end() :]
        text = text[: m.end()] + body + text[end:]
    return text


if __name__ == "__main__":
    page = Path(sys.argv[1])
    page.write_text(update(page.read_text(encoding="utf-8")), encoding="utf-8")
