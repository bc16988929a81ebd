"""Simulator tests: they need MuJoCo (the 'sim' extra) and skip cleanly without it."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

# A noise-free, drift-free robot whose controller model equals the plant: the physics checks.
IDEAL = {
    "perfect_model": True,
    "noise_std": 0.0,
    "quantum": 0.0,
    "drift": False,
    "stribeck": False,
}
