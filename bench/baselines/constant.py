"""Baseline 1: a constant per-joint threshold on |R|, R = LPF(I) − LPF(I_DM) (eq. 1).

The residue is the detector's own: the same cascade low-pass (§3.2, docs/detector.md D9) on I and
I_DM, so the baseline differs from the detector only in the threshold, a constant tuned to the
smallest value with no false alarm on the collision-free runs (``bench.metrics.zero_fa_threshold``)
instead of S_coll = α·(m̂err + Coll_bias) (eqs. 4, 17).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vcs_edge.detector.filters import section_gain, section_omega
from vcs_edge.detector.params import DEFAULT, DetectorParams

FloatArray = np.ndarray[Any, np.dtype[np.floating[Any]]]


def _low_pass(t: FloatArray, x: FloatArray, omega: float, order: int) -> FloatArray:
    """The detector's cascade: ``order`` exact first-order sections, at rest on x[0] at start."""
    y = np.empty_like(x)
    states = [x[0].copy() for _ in range(order)]
    y[0] = x[0]
    last_dt, gain = math.nan, 0.0
    for k in range(1, len(t)):
        dt = float(t[k] - t[k - 1])
        if dt != last_dt:  # the gain follows the actual interval, as in the detector
            last_dt, gain = dt, section_gain(omega, dt)
        inp = x[k]
        for s in states:
            s += gain * (inp - s)
            inp = s
        y[k] = inp
    return y


def filtered_residue(
    t: FloatArray, measured: FloatArray, model: FloatArray, params: DetectorParams = DEFAULT
) -> FloatArray:
    """R (N, n) exactly as the detector computes it (without its gap handling: runs have none)."""
    t = np.asarray(t, dtype=float)
    measured = np.asarray(measured, dtype=float)
    model = np.asarray(model, dtype=float)
    if not params.residue_filtered:
        return measured - model
    omega = section_omega(params.filter_cutoff_hz, params.filter_order)
    residue: FloatArray = _low_pass(t, measured, omega, params.filter_order) - _low_pass(
        t, model, omega, params.filter_order
    )
    return residue
