"""The paper's virtual collision sensor as a pure library (standard library; numpy for batch).

No clock, bus, files or logging: time comes from the samples. See docs/detector.md.
"""

from vcs_edge.detector.detector import MAX_JOINTS, Detector
from vcs_edge.detector.motion import MotionState
from vcs_edge.detector.params import (
    DEFAULT,
    LEVEL_ONLY,
    PAPER_LITERAL,
    PRESETS,
    BiasGuard,
    DetectorParams,
    LevelTest,
    preset,
)
from vcs_edge.detector.sensitivity import JointSensitivity, SensitivityState
from vcs_edge.detector.values import (
    BatchResult,
    Decision,
    DetectorCounters,
    DetectorState,
    Sample,
)

__all__ = [
    "DEFAULT",
    "LEVEL_ONLY",
    "MAX_JOINTS",
    "PAPER_LITERAL",
    "PRESETS",
    "BatchResult",
    "BiasGuard",
    "Decision",
    "Detector",
    "DetectorCounters",
    "DetectorParams",
    "DetectorState",
    "JointSensitivity",
    "LevelTest",
    "MotionState",
    "Sample",
    "SensitivityState",
    "preset",
]
