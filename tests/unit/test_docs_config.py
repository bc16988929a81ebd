"""docs/configuration.md's key tables are the declarations (vcs_edge/config/schema.py), the
loader takes the keys they declare, and ``check-config --show`` prints keys the loader reads
back to the same config."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.markdown import assert_well_formed, cells
from vcs_edge.config import RobotSection, iter_keys, load_config
from vcs_edge.config.doc import page_tables, table, update
from vcs_edge.config.schema import (
    NAMES_RULES,
    PAIRING_RULES,
    REF_RULES,
    SECTIONS,
    JointSignals,
    SignalsDefault,
    SignalsExplicit,
    TopLevel,
)
from vcs_edge.errors import ConfigError
from vcs_edge.frames import PairingConfig, ProtocolNames, SignalRef
from vcs_edge.values import specs

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "configuration.md"
DBC = ROOT / "configs" / "vcs_edge.dbc"


def test_the_doc_tables_are_drawn_from_the_declarations() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert update(text) == text, (
        "docs/configuration.md differs from the declarations; redraw it with "
        "`python -m vcs_edge.config.doc docs/configuration.md`"
    )


def test_every_declared_key_has_a_doc_and_every_frames_field_a_rule() -> None:
    assert set(PAIRING_RULES) == {f.name for f in dataclasses.fields(PairingConfig)}
    assert set(NAMES_RULES) == {f.name for f in dataclasses.fields(ProtocolNames)}
    assert set(REF_RULES) == {f.name for f in dataclasses.fields(SignalRef)}
    for heading, tables in page_tables().items():
        for spec in (s for keys in tables for s in keys):
            assert spec.rule.doc, f"{heading}: {spec.yaml} has no doc"


def test_every_documented_key_is_a_key_the_loader_takes() -> None:
    text = DOC.read_text(encoding="utf-8")
    tables = page_tables()
    assert set(tables) >= {"Top level", "`signals`"} | {f"`{s}`" for s in SECTIONS}
    for heading, keys in tables.items():
        body = re.split(rf"^## {re.escape(heading)}[^\n]*\n", text, flags=re.M)[1]
        body = body.split("\n## ")[0]
        documented = re.findall(r"^\| `([^`]+)` \|", body, flags=re.M)
        assert documented == [s.yaml for table in keys for s in table], heading


def _unknown_key_hint(tmp_path: Path, body: str) -> list[str]:
    """The keys an unknown-key error says the loader takes there."""
    path = tmp_path / "robot.yaml"
    head = f"robot: {{joints: 2}}\nbus: {{interface: virtual, channel: x}}\ndbc: {DBC}\n"
    path.write_text(head + body)
    with pytest.raises(ConfigError, match="unknown key; expected one of ") as info:
        load_config(path)
    return info.value.message.split("expected one of ")[1].split(", ")


def test_the_loader_takes_the_declared_top_level_and_signals_keys(tmp_path: Path) -> None:
    top, default, explicit, joint, ref = (
        [s.yaml for s in specs(c)]
        for c in (TopLevel, SignalsDefault, SignalsExplicit, JointSignals, SignalRef)
    )
    assert _unknown_key_hint(tmp_path, "zzz: 1\n") == top
    assert _unknown_key_hint(tmp_path, "signals: {zzz: 1}\n") == default + explicit
    joints = "signals:\n  joints:\n" + "".join(
        f"    - measured: {{message: VCS_MeasCurrent1, signal: I_J{j}}}\n"
        f"      feedforward: {{message: VCS_FfCurrent1, signal: Iff_J{j}}}\n"
        for j in (1, 2)
    )
    assert _unknown_key_hint(tmp_path, joints + "  zzz: 1\n") == default + explicit
    assert _unknown_key_hint(tmp_path, joints.replace("I_J1}", "I_J1, zzz: 1}")) == ref
    wrong = joints.replace("      feedforward", "      zzz: 1\n      feedforward", 1)
    assert _unknown_key_hint(tmp_path, wrong) == joint
    armed = joints + "  armed: {message: VCS_MeasCurrent1, signal: I_J1, zzz: 1}\n"
    assert _unknown_key_hint(tmp_path, armed) == [k for k in ref if k != "scale"]


def test_every_table_cell_is_one_cell() -> None:
    for tables in page_tables().values():
        for keys in tables:
            assert_well_formed(table(keys))
    (mode,) = (s for s in specs(RobotSection) if s.name == "mode")
    odd = dataclasses.replace(mode, rule=dataclasses.replace(mode.rule, doc="|R| `a|b`"))
    assert_well_formed(table((odd,)))  # an enum's choices and a doc's pipes are escaped
    assert cells(table((odd,)).splitlines()[-1]) == [
        "`mode`",
        "`protect` \\| `observe`",
        "`protect`",
        "\\|R\\| `a\\|b`",
    ]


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
