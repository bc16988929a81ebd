"""docs/configuration.md's key tables are the declarations (vcs_edge/config/schema.py), and
``check-config --show`` prints keys the loader reads back to the same config."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import yaml

from vcs_edge.config import iter_keys, load_config
from vcs_edge.config.doc import update
from vcs_edge.config.schema import NAMES_RULES, PAIRING_RULES, SECTIONS, section_specs
from vcs_edge.frames import PairingConfig, ProtocolNames

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "configuration.md"


def test_the_doc_tables_are_drawn_from_the_declarations() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert update(text) == text, (
        "docs/configuration.md differs from the declarations; redraw it with "
        "`python -m vcs_edge.config.doc docs/configuration.md`"
    )


def test_every_declared_key_has_a_doc_and_every_frames_field_a_rule() -> None:
    assert set(PAIRING_RULES) == {f.name for f in dataclasses.fields(PairingConfig)}
    assert set(NAMES_RULES) == {f.name for f in dataclasses.fields(ProtocolNames)}
    for section in SECTIONS:
        for spec in section_specs(section):
            assert spec.rule.doc, f"{section}.{spec.yaml} has no doc"


def test_every_documented_key_is_a_key_the_loader_takes() -> None:
    text = DOC.read_text(encoding="utf-8")
    for section in SECTIONS:
        body = re.split(rf"^## `{section}`[^\n]*\n", text, flags=re.M)[1].split("\n## ")[0]
        documented = re.findall(r"^\| `([^`]+)` \|", body, flags=re.M)
        assert documented == [s.yaml for s in section_specs(section)], section


def _nest(keys: list[tuple[str, Any]]) -> dict[str, Any]:
    """``a.b[2].c = v`` pairs back into mappings and lists."""
    root: dict[str, Any] = {}
    for path, value in keys:
        if value is None:  # a default; some keys take no null
            continue
        node: Any = root
        parts = re.findall(r"[^.\[\]]+|\[\d+\]", path)
        for part, following in zip(parts, [*parts[1:], None], strict=True):
            child: Any = [] if following and following.startswith("[") else {}
            if part.startswith("["):
                i = int(part[1:-1])
                while len(node) <= i:
                    node.append(child)
                if following is None:
                    node[i] = value
                node = node[i]
            elif following is None:
                node[part] = value
            else:
                node = node.setdefault(part, child)
    return root


def test_what_show_prints_loads_back_to_the_same_config(tmp_path: Path) -> None:
    for name in ("ns12.yaml", "cia402_example.yaml"):
        config = load_config(ROOT / "configs" / name)
        data = _nest(list(iter_keys(config)))
        data["signals"]["layout"] = "explicit"
        path = tmp_path / name
        path.write_text(yaml.safe_dump(data, allow_unicode=True))
        again = load_config(path)
        assert dataclasses.replace(again, path=config.path) == config
        assert again.config_hash == config.config_hash
