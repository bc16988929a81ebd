"""One YAML mapping read against its declared keys: each value checked by
:func:`vcs_edge.values.convert`, every error at its file, line and key path, every key not
declared (nor read by hand) an unknown key with the nearest declared one as a hint."""

from __future__ import annotations

import difflib
from typing import Any

from vcs_edge.config.yaml_marks import Marks
from vcs_edge.errors import ConfigError
from vcs_edge.values import Spec, convert, kind_of

_MISSING = object()


class Section:
    """Reads one mapping; every key must be consumed (``done``) or it is an unknown key."""

    def __init__(
        self, data: Any, path: str, file: str, marks: Marks, known: list[str] | None = None
    ) -> None:
        self.path = path
        self.file = file
        self.marks = marks
        self.known = known or []
        """The declared keys, for the 'did you mean' hint of an unknown key."""
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise self.error(f"expected a mapping, got {kind_of(data)}")
        self.data: dict[str, Any] = data
        self._used: set[str] = set()
        self._children: dict[str, Section] = {}

    def sub_path(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, message: str, key: str | None = None, *, at_key: bool = False) -> ConfigError:
        path = self.sub_path(key) if key is not None else self.path
        return ConfigError(
            message,
            path=self.file,
            line=self.marks.line(path, value=not at_key),
            key=path or None,
        )

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is _MISSING:
                where = f" in {self.path}" if self.path else ""
                raise self.error(f"missing required key{where}", key)
            return default
        return self.data[key]

    def section(self, key: str, *, required: bool = False) -> Section:
        """The mapping under ``key`` (read once: a declared dotted key and the hand-written
        code share it)."""
        if key not in self._children:
            value = self.raw(key, _MISSING if required else None)
            self._children[key] = Section(value, self.sub_path(key), self.file, self.marks)
        return self._children[key]

    def value(self, spec: Spec) -> Any:
        """The value of declared key ``spec`` (its default when absent), checked."""
        *parents, key = spec.yaml.split(".")
        s = self
        for parent in parents:
            s = s.section(parent)
        if key not in s.data:
            if spec.required:
                s.raw(key)  # raises: missing
            s._used.add(key)
            return spec.default
        try:
            return convert(spec, s.raw(key))
        except ConfigError as exc:
            raise s.error(exc.message, key) from None

    def declare(self, specs: tuple[Spec, ...]) -> Section:
        """Take the keys of ``specs`` as this mapping's known keys (nested ones too)."""
        for spec in specs:
            *parents, key = spec.yaml.split(".")
            s = self
            for parent in parents:
                if parent not in s.known:
                    s.known.append(parent)
                s = s.section(parent)
            if key not in s.known:
                s.known.append(key)
        return self

    def string(self, key: str, default: Any = _MISSING) -> Any:
        value = self.raw(key, default)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, str) or not value:
            raise self.error(f"expected a non-empty string, got {kind_of(value)}", key)
        return value

    def consume(self) -> None:
        """Every key read (by a reader that rejects unknown keys itself)."""
        self._used.update(self.data)

    def done(self) -> None:
        for child in self._children.values():
            child.done()
        for key in self.data:
            if key not in self._used:
                raise self.error(f"unknown key{near(key, self.known)}", key, at_key=True)


def near(word: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]!r}?"
    if choices:
        return f"; expected one of {', '.join(choices)}"
    return ""
