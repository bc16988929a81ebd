"""CAN frame layer: DBC-driven decode of current frames, cycle pairing, and the daemon protocol.

* :mod:`~vcs_edge.frames.spec` – which DBC signal is which joint value (:class:`CodecSpec`).
* :mod:`~vcs_edge.frames.codec` – :class:`Codec`: ``can.Message`` -> :class:`FramePart`.
* :mod:`~vcs_edge.frames.pairing` – :class:`Pairer`: frame parts -> a :class:`PairedSample` a cycle.
* :mod:`~vcs_edge.frames.protocol` – stop, status, counters and command frames, E2E protected.
* :mod:`~vcs_edge.frames.e2e` – CRC-8/SAE-J1850 and the counter rule.
* :mod:`~vcs_edge.frames.busload` – worst-case frame lengths and bus load.

Layouts are never written by hand here: they come from the DBC (``configs/vcs_edge.dbc``).
"""

# The detector's enum (its home); kept here only until daemon/core.py and cli/demo.py import it
# from vcs_edge.detector.
from vcs_edge.frames.busload import bus_load, frame_bits
from vcs_edge.frames.codec import Codec, CycleLayout, FramePart, Slot, can_filters_for
from vcs_edge.frames.e2e import crc8_sae_j1850, e2e_crc
from vcs_edge.frames.pairing import PairedSample, Pairer, PairingConfig, PairingStats
from vcs_edge.frames.protocol import (
    Command,
    CommandCode,
    CommandResult,
    CommandValidator,
    DaemonState,
    Protocol,
    ProtocolNames,
    Status,
    StatusCounters,
    StopFrame,
    StopReason,
)
from vcs_edge.frames.rejects import FrameRejected, RejectReason
from vcs_edge.frames.spec import CodecSpec, SignalRef, default_spec, load_database

__all__ = [
    "Codec",
    "CodecSpec",
    "Command",
    "CommandCode",
    "CommandResult",
    "CommandValidator",
    "CycleLayout",
    "DaemonState",
    "FramePart",
    "FrameRejected",
    "PairedSample",
    "Pairer",
    "PairingConfig",
    "PairingStats",
    "Protocol",
    "ProtocolNames",
    "RejectReason",
    "SignalRef",
    "Slot",
    "Status",
    "StatusCounters",
    "StopFrame",
    "StopReason",
    "bus_load",
    "can_filters_for",
    "crc8_sae_j1850",
    "default_spec",
    "e2e_crc",
    "frame_bits",
    "load_database",
]
