"""Lazy MuJoCo import, so that ``vcs-edge --help`` and ``replay`` work without the 'sim' extra."""

from __future__ import annotations

from types import ModuleType

from vcs_edge.errors import VcsEdgeError


class SimDependencyError(VcsEdgeError):
    """MuJoCo (the 'sim' extra) is not installed."""


def load_mujoco() -> ModuleType:
    try:
        import mujoco as module
    except ImportError as exc:
        raise SimDependencyError(
            "the simulator needs MuJoCo: install the 'sim' extra (pip install 'vcs-edge[sim]')"
        ) from exc
    loaded: ModuleType = module
    return loaded
