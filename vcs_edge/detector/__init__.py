"""The paper's virtual collision sensor as a pure library (standard library; numpy for batch).

No clock, bus, files or logging: time comes from the samples. See docs/detector.md.
"""

from vcs_edge.detector.detector import (
    MAX_JOINTS,
    BatchResult,
    Decision,
    Detector,
    DetectorCounters,
    DetectorState,
    Sample,
)
from vcs_edge.detector.motion import MotionState
from vcs_edge.detector.params import (
    DEFAULT,
    PAPER_LITERAL,
    PRESETS,
    BiasGuard,
    DetectorParams,
    preset,
)
from vcs_edge.detector.sensitivity import JointSensitivity, SensitivityState

__all__ = [
    "DEFAULT",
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
    "MotionState",
    "Sample",
    "SensitivityState",
    "preset",
]
