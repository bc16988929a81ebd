"""Small helpers over cantools objects shared by the codec and the protocol frames."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable

from cantools.database.can import Signal


def near_matches(word: str, choices: Iterable[str]) -> str:
    near = difflib.get_close_matches(word, list(choices), n=3, cutoff=0.6)
    if near:
        return "; near matches: " + ", ".join(near)
    return ""


def raw_bounds(signal: Signal) -> tuple[float, float]:
    """The DBC [min|max] as raw bounds (exact integer comparisons on the hot path)."""
    lo_phys = signal.minimum if signal.minimum is not None else -math.inf
    hi_phys = signal.maximum if signal.maximum is not None else math.inf
    scale, offset = float(signal.scale), float(signal.offset)
    a = (lo_phys - offset) / scale
    b = (hi_phys - offset) / scale
    lo, hi = (a, b) if scale > 0 else (b, a)
    if signal.is_float:
        return lo, hi
    # Tolerance: 40.955 / 0.005 is 8190.999999999999 in binary floating point.
    lo = math.ceil(lo - 1e-6) if math.isfinite(lo) else lo
    hi = math.floor(hi + 1e-6) if math.isfinite(hi) else hi
    return lo, hi
