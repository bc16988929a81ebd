"""A robot config's YAML composed into plain values, with the line of every key and value
(for ``FILE:LINE`` in errors), bounded so that any file ends in a clear error within seconds."""

from __future__ import annotations

from typing import Any

import yaml

from vcs_edge.errors import ConfigError


class Marks:
    """Line numbers (1-based) of every key and value, by dotted path (``a.b[2].c``)."""

    def __init__(self) -> None:
        self.key_line: dict[str, int] = {}
        self.value_line: dict[str, int] = {}

    def line(self, path: str, *, value: bool = True) -> int | None:
        # The path itself, else its longest known prefix.
        p = path
        while True:
            table = self.value_line if value else self.key_line
            if p in table:
                return table[p]
            if p in self.value_line:
                return self.value_line[p]
            cut = max(p.rfind("."), p.rfind("["))
            if cut <= 0:
                return self.value_line.get("")
            p = p[:cut]


#: Bounds on a config file, so that loading one ends in a clear error (exit 2) well inside the
#: unit's start timeout, whatever the file: a robot config is a few kB, a dozen levels deep,
#: a few hundred values. Aliases are allowed, but count as the copies they expand to.
MAX_CONFIG_BYTES = 64 * 1024  # PyYAML composes 64 KiB of dense flow lists in a few seconds
MAX_DEPTH = 32
MAX_VALUES = 100_000
MAX_INTEGER = 2**63  # no key takes more; beyond, float() overflows or int() refuses the digits


def compose(text: str, file: str) -> tuple[Any, Marks]:
    loader = yaml.SafeLoader(text)
    marks = Marks()
    count = 0
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:  # PyYAML's composer recurses per level
            raise ConfigError(
                f"nested too deep (expected at most {MAX_DEPTH} levels)", path=file
            ) from None
        if node is None:
            raise ConfigError("the file is empty; expected a mapping", path=file, line=1)

        def build(n: yaml.Node, path: str, depth: int = 0) -> Any:
            nonlocal count
            line = n.start_mark.line + 1
            count += 1
            if count > MAX_VALUES:
                raise ConfigError(
                    f"more than {MAX_VALUES} values (YAML aliases count as the copies they "
                    "expand to)",
                    path=file,
                    line=line,
                    key=path or None,
                )
            if depth > MAX_DEPTH:
                raise ConfigError(
                    f"nested deeper than {MAX_DEPTH} levels", path=file, line=line, key=path
                )
            marks.value_line[path] = line
            if isinstance(n, yaml.MappingNode):
                out: dict[str, Any] = {}
                for k, v in n.value:
                    key = scalar(k, path) if isinstance(k, yaml.ScalarNode) else None
                    if not isinstance(key, str):
                        raise ConfigError(
                            f"keys must be strings, got {k.value!r}"[:200]
                            if isinstance(k, yaml.ScalarNode)
                            else "keys must be strings, got a collection",
                            path=file,
                            line=k.start_mark.line + 1,
                            key=path or None,
                        )
                    sub = f"{path}.{key}" if path else key
                    if key in out:
                        raise ConfigError(
                            "duplicate key", path=file, line=k.start_mark.line + 1, key=sub
                        )
                    marks.key_line[sub] = k.start_mark.line + 1
                    out[key] = build(v, sub, depth + 1)
                return out
            if isinstance(n, yaml.SequenceNode):
                items = []
                for i, v in enumerate(n.value):
                    sub = f"{path}[{i}]"
                    marks.key_line[sub] = v.start_mark.line + 1
                    items.append(build(v, sub, depth + 1))
                return items
            return scalar(n, path)

        def scalar(n: yaml.Node, path: str) -> Any:
            line = n.start_mark.line + 1
            try:
                value = loader.construct_object(n)
            # PyYAML's scalar constructors fail with these on values such as an integer of
            # more than 4300 digits, `!!bool foo`, `!!int ""` or `!!timestamp x`
            except (ValueError, KeyError, IndexError, AttributeError, TypeError) as exc:
                why = str(exc).split(";")[0] or type(exc).__name__  # not Python's advice
                raise ConfigError(
                    f"not a usable value: {why}"[:200],
                    path=file,
                    line=line,
                    key=path or None,
                ) from None
            if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= MAX_INTEGER:
                raise ConfigError(
                    f"expected an integer below 2**63, got one of {value.bit_length()} bits",
                    path=file,
                    line=line,
                    key=path or None,
                )
            return value

        return build(node, ""), marks
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise ConfigError(f"not valid YAML: {exc.problem or exc}", path=file, line=line) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"not valid YAML: {exc}", path=file) from None
    finally:
        loader.dispose()
