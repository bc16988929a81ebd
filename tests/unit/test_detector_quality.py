"""Detection quality against a tuned constant threshold, on a small synthetic set.

The full figures (more seeds, 100 Hz and 1 kHz) are in docs/detector.md and come from
``python -m bench.detector_quality``; this is the regression guard that the claims still hold.
"""

from __future__ import annotations

from typing import Any

import pytest

from bench.detector_quality import evaluate
from vcs_edge.detector import DEFAULT, LEVEL_ONLY, PAPER_LITERAL


def _count(summary: dict[str, Any]) -> int:
    return int(summary["detected"].split("/")[0])


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    params = DEFAULT.updated({"coll_bias0_a": 0.5})
    return evaluate(params, rates=(100.0,), seeds=3, peaks=(0.6, 1.2), workers=1)["100Hz"]


def test_no_false_alarm_on_collision_free_runs_with_drift(report: dict[str, Any]) -> None:
    for mode in ("basic", "adaptive"):
        assert report[f"fa_{mode}_clean"] == 0
        assert report[f"fa_{mode}_collision_runs"] == 0


def test_catches_more_collisions_than_a_tuned_constant_threshold(report: dict[str, Any]) -> None:
    totals = report["totals"]
    assert _count(totals["adaptive"]) > _count(totals["constant"])


def test_sooner_than_the_constant_threshold_and_adaptive_sooner_than_basic(
    report: dict[str, Any],
) -> None:
    paired = report["paired_ms"]
    assert paired["adaptive-constant"]["n"] > 0
    assert paired["adaptive-constant"]["median_diff_ms"] < 0
    assert paired["adaptive-basic"]["n"] > 0
    assert paired["adaptive-basic"]["median_diff_ms"] < 0


def test_every_phase_is_caught_by_the_adaptive_mode(report: dict[str, Any]) -> None:
    for phase in ("steady", "moving", "reversing"):
        rows = [row for name, row in report["table"].items() if name.startswith(phase)]
        assert sum(_count(row["adaptive"]) for row in rows) > 0, phase


def test_the_literal_reading_misses_in_basic_mode() -> None:
    """Issue A: the literal reading loses to the constant threshold in basic mode, and to the
    same level test with D1–D15 (``level-only``; the default's basic mode is the change test
    alone, D16, and is compared in docs/detector.md)."""
    def basic(params: Any) -> dict[str, Any]:
        return evaluate(params.updated({"coll_bias0_a": 0.5}), rates=(100.0,), seeds=3,
                        peaks=(0.6, 1.2), workers=1)["100Hz"]["totals"]
    literal, ours = basic(PAPER_LITERAL), basic(LEVEL_ONLY)
    assert _count(literal["basic"]) < _count(ours["basic"])
    assert _count(literal["basic"]) < _count(literal["constant"])
