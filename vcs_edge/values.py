"""One value check for every key a user sets: config keys, detector parameters, sim overrides.

A dataclass field declares what it takes once: its annotation is the type, its default the
default, and :func:`checked_field` puts the range, unit and doc in the field's metadata.
:func:`specs` reads that back; :func:`convert` turns a YAML/JSON value (or, with
``text=True``, a command-line word) into the declared type, or raises :class:`ConfigError`
with ``key`` set and what was expected, so that the caller can add the file and line. Pure:
the detector imports it.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from functools import cache
from pathlib import Path
from typing import Any

from vcs_edge.errors import ConfigError

RULE = "vcs_edge.rule"
"""The key of a field's :class:`Rule` in ``dataclasses.field(metadata=...)``."""

class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
"""The default of a key that must be given."""


@dataclass(frozen=True, slots=True)
class Rule:
    """What a key takes beyond its type, and what the docs say of it."""

    gt: float | None = None
    ge: float | None = None
    le: float | None = None
    finite: bool = True
    """Refuse ±inf (NaN is always refused); with False, ``inf`` is also accepted as text."""
    nonzero: bool = False
    unit: str = ""
    doc: str = ""
    yaml: str | None = None
    """The key's dotted path in its YAML section, when not the field's name."""
    missing: Any = REQUIRED
    """The value of an absent key for a field the dataclass must require (positional order)."""
    doc_type: str | None = None
    """The docs' type column, where the one derived from the type says too little."""
    doc_default: str | None = None
    """The docs' default column, where the default is computed at load time."""


def checked_field(
    default: Any = REQUIRED, doc: str = "", *, factory: Any = None, **rule: Any
) -> Any:
    """A dataclass field with its default (or ``factory``) and its :class:`Rule`."""
    meta = {RULE: Rule(doc=doc, **rule)}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclass(frozen=True, slots=True)
class Spec:
    """A field's rule resolved against its annotation."""

    name: str
    kind: Any
    """bool, int, float, str, Path, an Enum class; anything else is read by hand."""
    nullable: bool
    listable: bool
    """A number or a tuple of numbers (one per joint)."""
    default: Any
    rule: Rule

    @property
    def yaml(self) -> str:
        return self.rule.yaml or self.name

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def expected(self) -> str:
        """What the key takes, as an error message says it: ``an integer in 1..16``."""
        r = self.rule
        if isinstance(self.kind, type) and issubclass(self.kind, Enum):
            text = "one of " + ", ".join(str(m.value) for m in self.kind)
        elif self.kind is bool:
            text = "true or false"
        elif self.kind is int:
            text = "an integer" + _int_range(r)
        elif self.kind is float:
            text = _number_range(r)
        else:
            text = "a non-empty string"
        if self.listable:
            text += " (or a list of them, one per joint)"
        if self.nullable:
            text += " or null"
        return text


def _int_range(r: Rule) -> str:
    lo = r.ge if r.ge is not None else (r.gt + 1 if r.gt is not None else None)
    if lo is not None and r.le is not None:
        return f" in {int(lo)}..{int(r.le)}"
    if lo is not None:
        return f" ≥ {int(lo)}"
    if r.le is not None:
        return f" ≤ {int(r.le)}"
    return ""


def _number_range(r: Rule) -> str:
    unit = f" {r.unit}" if r.unit else ""
    if r.ge is not None and r.le is not None:
        return f"{r.ge:g} to {r.le:g}{unit}"
    if r.gt is not None and r.le is not None:
        return f"a number > {r.gt:g} and ≤ {r.le:g}{unit}"
    if r.gt is not None:
        return f"a number > {r.gt:g}"
    if r.ge is not None:
        return f"a number ≥ {r.ge:g}"
    if r.le is not None:
        return f"a number ≤ {r.le:g}"
    return "a non-zero number" if r.nonzero else "a number"


@cache
def specs(cls: type, extra: tuple[tuple[str, Rule], ...] = ()) -> tuple[Spec, ...]:
    """The :class:`Spec` of every field of dataclass ``cls``; ``extra`` gives the rules of a
    dataclass declared elsewhere (the frames layer's, which has no rules in its metadata)."""
    hints = typing.get_type_hints(cls)
    given = dict(extra)
    out = []
    for f in dataclasses.fields(cls):
        rule = given.get(f.name) or f.metadata.get(RULE) or Rule()
        kind, nullable, listable = _resolve(hints[f.name])
        default: Any = f.default
        if default is dataclasses.MISSING and f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()  # type: ignore[operator]  # narrowed above
        if default is dataclasses.MISSING:
            default = rule.missing
        out.append(Spec(f.name, kind, nullable, listable, default, rule))
    return tuple(out)


def _resolve(hint: Any) -> tuple[Any, bool, bool]:
    if typing.get_origin(hint) not in (typing.Union, types.UnionType):
        return hint, False, False
    members = [a for a in typing.get_args(hint) if a is not type(None)]
    nullable = len(members) < len(typing.get_args(hint))
    listable = any(typing.get_origin(a) is tuple for a in members)
    plain = [a for a in members if typing.get_origin(a) is not tuple]
    return (plain[0] if plain else members[0]), nullable, listable


_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}
_INF = {"inf", ".inf", "infinity", "+inf"}


def convert(spec: Spec, value: Any, *, text: bool = False) -> Any:
    """``value`` as ``spec``'s type, checked against its rule. ``text``: also accept the words
    of a command line (``yes``, ``2.5``, an enum's name in any case)."""
    return _check(spec, value, text=text, exact=False)


def check(spec: Spec, value: Any) -> None:
    """Raise unless ``value`` already is a valid value of ``spec`` (a dataclass's own check)."""
    _check(spec, value, text=False, exact=True)


def _check(spec: Spec, value: Any, *, text: bool, exact: bool) -> Any:
    if value is None:
        if spec.nullable:
            return None
        raise _error(spec, "nothing (null)")
    if spec.listable and isinstance(value, (list, tuple)):
        if exact and not isinstance(value, tuple):
            raise _error(spec, _describe(value))
        items = tuple(_scalar(spec, v, text=text, exact=exact) for v in value)
        return value if exact else items
    return _scalar(spec, value, text=text, exact=exact)


def _scalar(spec: Spec, value: Any, *, text: bool, exact: bool) -> Any:
    kind = spec.kind
    if isinstance(kind, type) and issubclass(kind, Enum):
        if isinstance(value, kind):
            return value
        if not exact:
            for member in kind:
                if member.value == value:
                    return member
                if text and str(value).lower() in (str(member.value).lower(), member.name.lower()):
                    return member
        raise _error(spec, repr(value))
    if kind is bool:
        word = str(value).lower()
        if text and not isinstance(value, bool) and word in _TRUE | _FALSE:
            return word in _TRUE
        if not isinstance(value, bool):
            raise _error(spec, repr(value))
        return value
    if kind is int or kind is float:
        return _number(spec, value, text=text, exact=exact)
    if kind is str or kind is Path:
        if not isinstance(value, str) or not value:
            raise _error(spec, _describe(value))
        return value
    return value  # read by hand (a mapping, a host and port)


def _number(spec: Spec, value: Any, *, text: bool, exact: bool) -> Any:
    r = spec.rule
    number: float
    if isinstance(value, str) and not exact and (text or not r.finite):
        word = value.strip().lower()
        if word in _INF and not r.finite:
            number = math.inf
        elif text:
            try:
                number = float(word)
            except ValueError:
                raise _error(spec, _describe(value)) from None
        else:
            raise _error(spec, _describe(value))
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _error(spec, _describe(value))
    else:
        number = value
    if spec.kind is int:
        integral = isinstance(number, int) or (text and float(number).is_integer())
        if not integral:
            raise _error(spec, repr(value))
        number = int(number)
    if r.finite and math.isinf(number):
        raise ConfigError(f"expected a finite number, got {number}", key=spec.name)
    if math.isnan(number):
        raise _error(spec, f"{number}")
    low = (r.gt is not None and number <= r.gt) or (r.ge is not None and number < r.ge)
    if low or (r.le is not None and number > r.le) or (r.nonzero and number == 0):
        raise _error(spec, f"{number}" if spec.kind is int else f"{number:g}")
    if exact:
        return value
    return number if spec.kind is int else float(number)


def _error(spec: Spec, got: str) -> ConfigError:
    return ConfigError(f"expected {spec.expected()}, got {got}", key=spec.name)


def kind_of(value: Any) -> str:
    """What a YAML value is, in words: ``a string``, ``nothing (null)``."""
    if value is None:
        return "nothing (null)"
    return {
        dict: "a mapping",
        list: "a list",
        tuple: "a list",
        str: "a string",
        bool: "a boolean",
        int: "an integer",
        float: "a number",
    }.get(type(value), type(value).__name__)


def _describe(value: Any) -> str:
    if value is None:
        return kind_of(value)
    return f"{kind_of(value)} {value!r}"[:200]


def spec_map(cls: type, extra: Mapping[str, Rule] | None = None) -> dict[str, Spec]:
    """:func:`specs` by field name."""
    return {s.name: s for s in specs(cls, tuple((extra or {}).items()))}
