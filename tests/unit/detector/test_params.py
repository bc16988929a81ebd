"""DetectorParams: validation, updated() from plain mappings, presets."""

from __future__ import annotations

import dataclasses
import math

import pytest

from vcs_edge.detector import (
    DEFAULT,
    LEVEL_ONLY,
    PAPER_LITERAL,
    PRESETS,
    BiasGuard,
    Detector,
    DetectorParams,
    LevelTest,
    preset,
)
from vcs_edge.errors import ConfigError

BAD_VALUES = [
    ("filter_cutoff_hz", 0.0),
    ("filter_cutoff_hz", -15.0),
    ("filter_cutoff_hz", math.nan),
    ("filter_cutoff_hz", 250.0),  # beyond the paper's 10–20 Hz by far
    ("filter_order", 0),
    ("filter_order", 5),
    ("filter_order", 2.0),
    ("noise_tau_s", 0.0),
    ("noise_k", -1.0),
    ("impulse_k", 3.0),  # not above noise_k = 4
    ("noise_clip_k", 0.0),
    ("noise_floor_aps", 0.0),
    ("steady_didm_aps", -0.1),
    ("steady_ddidm_aps2", math.nan),
    ("moving_sync_ratio", -0.5),
    ("ts_s", 0.0),
    ("ts_s", -0.2),
    ("delta", -0.01),
    ("delta", 1.01),
    ("delta", math.nan),
    ("estimator_delay_s", -0.06),
    ("steady_window_s", 0.0),
    ("coll_bias0_a", -1.0),
    ("coll_bias0_a", math.inf),
    ("coll_bias0_a", (1.0, -0.5)),
    ("coll_bias_floor_a", math.nan),
    ("alpha", 0.99),
    ("alpha", math.nan),
    ("tau_a_s", 0.0),
    ("learning_cycles", 0),
    ("learning_cycles", 1.5),
    ("learning_time_s", 0.0),
    ("learning_time_s", -1.0),
    ("cycle_length_s", 0.0),
    ("confirm_s", -0.5),
    ("freeze_hold_s", -0.1),
    ("freeze_max_s", -1.0),
    ("warmup_s", -0.5),
    ("max_gap_s", 0.0),
    ("bias_guard", "committed-ident"),  # the enum, not its string, in the dataclass
]
if "unsteady_buffer_s" in DetectorParams.field_names():
    BAD_VALUES += [("unsteady_buffer_s", 0.0), ("unsteady_buffer_s", -1.0)]


@pytest.mark.parametrize(("key", "value"), BAD_VALUES, ids=lambda v: repr(v))
def test_bad_value_raises_config_error_with_its_key(key: str, value: object) -> None:
    with pytest.raises(ConfigError) as err:
        DetectorParams(**{key: value})
    assert err.value.key == key
    assert str(err.value).startswith(f"{key}: ")


def test_boundary_values_are_accepted() -> None:
    p = DetectorParams(delta=0.0, alpha=1.0, estimator_delay_s=0.0, confirm_s=0.0,
                       warmup_s=0.0, freeze_hold_s=0.0, freeze_max_s=0.0, filter_order=4,
                       filter_cutoff_hz=200.0, coll_bias0_a=0.0, learning_cycles=1)
    assert p.delta == 0.0 and p.filter_order == 4


def test_per_joint_values_must_match_the_joint_count() -> None:
    p = DetectorParams(coll_bias0_a=(1.0, 2.0), coll_bias_floor_a=0.2)
    assert p.per_joint(2) == ((1.0, 2.0), (0.2, 0.2))
    with pytest.raises(ConfigError) as err:
        Detector(3, p)
    assert err.value.key == "coll_bias0_a"


def test_detector_joint_count_limits() -> None:
    for n in (0, 13):
        with pytest.raises(ValueError):
            Detector(n)
    with pytest.raises(TypeError):
        Detector(2.0)  # type: ignore[arg-type]
    assert Detector(12).n_joints == 12


# --- updated() ---------------------------------------------------------------------------------


def test_updated_rejects_unknown_keys_with_a_hint() -> None:
    with pytest.raises(ConfigError) as err:
        DEFAULT.updated({"tau_a": 10})
    assert err.value.key == "tau_a"
    assert "tau_a_s" in str(err.value)
    with pytest.raises(ConfigError) as err:
        DEFAULT.updated({"preset": "x"})  # not settable from a mapping
    assert err.value.key == "preset"
    with pytest.raises(ConfigError) as err:
        DEFAULT.updated({"zzz": 1})
    assert err.value.key == "zzz" and "did you mean" not in str(err.value)


def test_updated_coerces_types() -> None:
    p = DEFAULT.updated({
        "ts_s": 1,  # int → float
        "steady_window_s": "inf",  # YAML-ish infinity
        "moving_sync_ratio": ".inf",
        "coll_bias0_a": [1, 0.5, 2],  # list → tuple of floats
        "learning_time_s": None,
        "bias_guard": "none",
        "residue_filtered": False,
        "filter_order": 3,
    })
    assert p.ts_s == 1.0 and type(p.ts_s) is float
    assert p.steady_window_s == math.inf and p.moving_sync_ratio == math.inf
    assert p.coll_bias0_a == (1.0, 0.5, 2.0) and all(type(v) is float for v in p.coll_bias0_a)
    assert p.learning_time_s is None
    assert p.bias_guard is BiasGuard.NONE
    assert p.residue_filtered is False and p.filter_order == 3
    # everything else unchanged
    assert p.alpha == DEFAULT.alpha and p.delta == DEFAULT.delta
    # updated() does not modify its receiver
    assert DEFAULT.ts_s == 0.2


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("ts_s", "0.2"),  # a string is not a number
        ("ts_s", None),
        ("ts_s", True),  # nor is a bool
        ("residue_filtered", 1),
        ("residue_filtered", "yes"),
        ("filter_order", 2.0),
        ("filter_order", True),
        ("learning_cycles", "3"),
        ("coll_bias0_a", [1.0, "x"]),
        ("coll_bias0_a", "x"),
        ("bias_guard", "sometimes"),
        ("delta", 2),  # the right type, but out of range: validation runs too
        ("filter_cutoff_hz", "inf"),
    ],
)
def test_updated_rejects_bad_types_and_values(key: str, value: object) -> None:
    with pytest.raises(ConfigError) as err:
        DEFAULT.updated({key: value})
    assert err.value.key == key


def test_every_field_is_settable_by_name() -> None:
    assert set(DetectorParams.field_names()) == {
        f.name for f in dataclasses.fields(DetectorParams)} - {"preset"}
    for name in DetectorParams.field_names():
        assert DEFAULT.updated({name: DEFAULT.as_dict()[name]}) == DEFAULT


# --- presets -------------------------------------------------------------------------------------


def test_paper_literal_preset() -> None:
    p = PAPER_LITERAL
    assert p.moving_sync_ratio == math.inf  # Fig. 8b: same sign is enough
    assert p.estimator_delay_s == 0.0  # no D1
    assert p.steady_window_s == math.inf  # eq. 7 over the whole steady interval
    assert p.coll_bias_floor_a == 0.0  # no D8
    assert p.confirm_s == 0.0  # eq. 13 applied at once (no D5)
    assert p.freeze_hold_s == 0.0 and p.freeze_max_s == 0.0  # no D7
    assert p.bias_guard is BiasGuard.NONE  # eq. 14 as written (no D6)
    assert p.residue_change_s == 0.0 and p.level_test is LevelTest.ALWAYS  # R alone (no D16)
    assert p.ident_margin == 1.0  # eq. 15 as written (no D17)
    assert p.preset == "paper-literal"
    changed = {k for k, v in p.as_dict().items() if DEFAULT.as_dict()[k] != v}
    assert changed == {
        "moving_sync_ratio", "estimator_delay_s", "steady_window_s", "coll_bias_floor_a",
        "confirm_s", "freeze_hold_s", "freeze_max_s", "bias_guard", "preset",
        "residue_change_s", "ident_margin",
    }, "everything else as the default"


def test_level_only_preset_is_the_default_without_d16_d17() -> None:
    changed = {k for k, v in LEVEL_ONLY.as_dict().items() if DEFAULT.as_dict()[k] != v}
    assert changed == {"residue_change_s", "ident_margin", "preset"}
    assert LEVEL_ONLY.residue_change_s == 0.0 and LEVEL_ONLY.level_test is LevelTest.ALWAYS


def test_no_change_test_needs_the_level_test_from_the_start() -> None:
    with pytest.raises(ConfigError) as e:
        DetectorParams(residue_change_s=0.0, level_test=LevelTest.LEARNED)
    assert e.value.key == "level_test"


def test_paper_values_in_the_default() -> None:
    assert DEFAULT.ts_s == 0.2  # eq. 8
    assert DEFAULT.delta == 0.5  # eq. 9, §6
    assert DEFAULT.learning_cycles == 3  # §6
    assert 10.0 <= DEFAULT.filter_cutoff_hz <= 20.0  # §3.2
    assert DEFAULT.alpha > 1.0  # eq. 17


def test_preset_lookup() -> None:
    assert preset("default") is DEFAULT and preset("paper-literal") is PAPER_LITERAL
    assert preset("level-only") is LEVEL_ONLY
    assert set(PRESETS) == {"default", "level-only", "paper-literal"}
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("fast")
    # the preset name is a label, not part of the parameter set's identity
    assert DEFAULT.with_overrides(preset="x") == DEFAULT


def test_as_dict_is_plain() -> None:
    d = DetectorParams(coll_bias0_a=(1.0, 2.0)).as_dict()
    assert d["bias_guard"] == "committed-ident" and d["coll_bias0_a"] == [1.0, 2.0]
    assert DEFAULT.updated({k: v for k, v in d.items() if k != "preset"}) == DetectorParams(
        coll_bias0_a=(1.0, 2.0))


# ------------------------------------------- the shared value check (vcs_edge/values.py)


def test_a_parameter_is_read_as_its_annotated_type_with_its_declared_range():
    from vcs_edge.values import checked_field, convert, spec_map

    @dataclasses.dataclass(frozen=True)
    class Params:
        count: int = checked_field(3, ge=1)
        gain: float | None = checked_field(None, gt=0)

    specs = spec_map(Params)
    assert convert(specs["count"], 4) == 4 and isinstance(convert(specs["count"], 4), int)
    with pytest.raises(ConfigError, match="integer ≥ 1") as err:
        convert(specs["count"], 2.5)  # an int field never becomes a float
    assert err.value.key == "count"
    assert convert(specs["gain"], 2) == 2.0 and isinstance(convert(specs["gain"], 2), float)
    assert convert(specs["gain"], None) is None
    with pytest.raises(ConfigError, match="> 0 or null"):
        convert(specs["gain"], 0)
    assert DEFAULT.updated({"filter_order": 3}).filter_order == 3
    assert isinstance(DEFAULT.updated({"alpha": 2}).alpha, float)


def test_the_constructor_rejects_a_wrong_type_as_a_config_error():
    with pytest.raises(ConfigError) as err:
        DetectorParams(filter_cutoff_hz="15")  # type: ignore[arg-type]  # a wrong type on purpose
    assert err.value.key == "filter_cutoff_hz"
    with pytest.raises(ConfigError, match="true or false"):
        DetectorParams(residue_filtered=1)  # type: ignore[arg-type]
