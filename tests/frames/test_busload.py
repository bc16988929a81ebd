"""Frame lengths and the bus-load figures stated in docs/protocol.md."""

from __future__ import annotations

import pytest
from cantools.database.can import Database

from vcs_edge.frames import Codec, bus_load, default_spec, frame_bits

from .conftest import cia402_spec


@pytest.mark.parametrize(
    ("dlc", "extended", "worst", "bits"),
    [
        (8, False, True, 135),
        (8, False, False, 111),
        (0, False, True, 55),
        (5, False, True, 105),
        (4, False, True, 95),
        (2, False, True, 75),
        (1, False, True, 65),
        (8, True, True, 160),
    ],
)
def test_frame_bits(dlc: int, extended: bool, worst: bool, bits: int) -> None:
    assert frame_bits(dlc, extended=extended, worst_case=worst) == bits


def test_frame_bits_rejects_fd_lengths() -> None:
    with pytest.raises(ValueError):
        frame_bits(9)


def cycle_traffic(codec: Codec, rate_hz: float) -> list[tuple[int, float]]:
    return [(slot.length, rate_hz) for slot in codec.layout.slots]


def test_default_protocol_six_joints_at_1khz(db: Database) -> None:
    traffic = cycle_traffic(Codec(db, default_spec(6)), 1000.0)
    assert bus_load(traffic, 1_000_000) == pytest.approx(0.540)
    assert bus_load(traffic, 1_000_000, worst_case=False) == pytest.approx(0.444)
    status = [(8, 10.0), (8, 1.0)]
    assert bus_load(traffic + status, 1_000_000) == pytest.approx(0.541485)
    assert bus_load(traffic, 500_000) > 1.0  # does not fit a 500 kbit/s bus


def test_default_protocol_nine_and_twelve_joints(db: Database) -> None:
    """Three currents per frame (the CRC byte takes the fourth's room): 9 joints fit 1 kHz on
    a 1 Mbit/s bus, 12 joints (4 + 4 frames) do not; at 500 Hz they do (docs/protocol.md)."""
    nine = cycle_traffic(Codec(db, default_spec(9)), 1000.0)
    assert bus_load(nine, 1_000_000) == pytest.approx(0.810)
    twelve = Codec(db, default_spec(12))
    assert bus_load(cycle_traffic(twelve, 1000.0), 1_000_000) == pytest.approx(1.080)
    assert bus_load(cycle_traffic(twelve, 500.0), 1_000_000) == pytest.approx(0.540)


def test_one_frame_per_joint_and_signal(db: Database) -> None:
    # 6 joints x 2 signals x 1 kHz = 12 k frames/s: DLC 2 leaves 10 %, DLC 3 (+ counter) overflows.
    assert bus_load([(2, 12_000.0)], 1_000_000) == pytest.approx(0.900)
    assert bus_load([(3, 12_000.0)], 1_000_000) == pytest.approx(1.020)


def test_cia402_example_load(cia_db: Database) -> None:
    codec = Codec(cia_db, cia402_spec())
    sync = [(0, 1.0)]
    per_cycle = [(dlc, 1.0) for dlc, _ in cycle_traffic(codec, 1.0)] + sync
    bits = bus_load(per_cycle, 1.0)
    assert bits == 1140
    assert bits * 1000 / 1_000_000 > 1.0  # 1 kHz does not fit
    assert bits * 500 / 1_000_000 == pytest.approx(0.570)
