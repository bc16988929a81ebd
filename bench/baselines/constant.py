"""Baseline 1: a constant per-joint threshold on |R|, R = LPF(I) − LPF(I_DM) (eq. 1).

The residue is the detector's own (its ``run_batch``: the same cascade low-pass, §3.2,
docs/detector.md D9), so the baseline differs from the detector only in the threshold, a
constant tuned to the smallest value with no false alarm on the collision-free runs
(``bench.metrics.zero_fa_threshold``) instead of S_coll = α·(m̂err + Coll_bias) (eqs. 4, 17).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vcs_edge.detector import Detector
from vcs_edge.detector.params import DEFAULT, DetectorParams

FloatArray = np.ndarray[Any, np.dtype[np.floating[Any]]]


def filtered_residue(
    t: FloatArray, measured: FloatArray, model: FloatArray, params: DetectorParams = DEFAULT
) -> FloatArray:
    """R (N, n) of the detector on these arrays (R does not depend on the adaptation)."""
    measured = np.asarray(measured, dtype=float)
    residue: FloatArray = Detector(measured.shape[1], params).run_batch(t, measured, model).residue
    return residue
