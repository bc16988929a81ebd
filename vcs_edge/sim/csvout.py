"""The simulator's CSV format, read by ``vcs-edge replay`` without column flags.

Columns: ``t, i_1..i_n, idm_1..idm_n, cycle_start, contact, contact_force, q_1..q_n,
qd_1..qd_n``. Every float has a fixed format, so the same run gives the same bytes.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TextIO

from vcs_edge.sim.simulation import SimSample

# fixed formats: time in µs, currents in 0.1 mA (the ADC quantum is 1 mA), force in 0.01 N,
# angles in µrad, velocities in 10 µrad/s
_T, _I, _F, _Q, _QD = "{:.6f}", "{:.4f}", "{:.2f}", "{:.6f}", "{:.5f}"


def header(n_joints: int) -> list[str]:
    joints = range(1, n_joints + 1)
    return [
        "t",
        *(f"i_{j}" for j in joints),
        *(f"idm_{j}" for j in joints),
        "cycle_start",
        "contact",
        "contact_force",
        *(f"q_{j}" for j in joints),
        *(f"qd_{j}" for j in joints),
    ]


def _clean(text: str) -> str:
    # "-0.0000" and "0.0000" are the same value: print one of them, for byte-stable diffs
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def format_row(sample: SimSample) -> str:
    fields = [_T.format(sample.t)]
    fields += [_clean(_I.format(v)) for v in sample.measured]
    fields += [_clean(_I.format(v)) for v in sample.feedforward]
    fields += ["1" if sample.cycle_start else "0", "1" if sample.contact else "0"]
    fields.append(_F.format(sample.contact_force))
    fields += [_clean(_Q.format(v)) for v in sample.q]
    fields += [_clean(_QD.format(v)) for v in sample.qd]
    return ",".join(fields)


def write_csv(samples: Iterable[SimSample], out: TextIO, n_joints: int) -> int:
    """Write the header and one row per sample; returns the number of rows."""
    out.write(",".join(header(n_joints)) + "\n")
    rows = 0
    for sample in samples:
        out.write(format_row(sample) + "\n")
        rows += 1
    return rows
