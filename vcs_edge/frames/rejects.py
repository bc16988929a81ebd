"""Why a frame was refused: one reason code per rejection, so the daemon can count them."""

from __future__ import annotations

from enum import Enum

from vcs_edge.errors import FrameError


class RejectReason(Enum):
    """Reason a received frame was refused by the codec or the command validator."""

    UNKNOWN_ID = "unknown_id"  # no message in the codec has this CAN ID
    WRONG_ID = "wrong_id"  # a command validator got a frame that is not the command frame
    NOT_DATA_FRAME = "not_data_frame"  # remote, error or FD frame where classic data is due
    WRONG_DLC = "wrong_dlc"  # payload length differs from the DBC message length
    DECODE_FAILED = "decode_failed"  # cantools could not unpack the payload
    OUT_OF_RANGE = "out_of_range"  # a signal is outside its DBC [min|max] (or NaN)
    BAD_CRC = "bad_crc"  # E2E CRC mismatch
    REPLAYED = "replayed"  # E2E counter equal to the last accepted one
    # E2E counter went back or jumped by more than allowed; or a current frame's cycle counter
    # jumped and the next frame did not confirm it (Pairer, PairingStats.counter_jumps)
    COUNTER_JUMP = "counter_jump"
    UNKNOWN_COMMAND = "unknown_command"  # command code not in CommandCode
    BAD_ARGUMENT = "bad_argument"  # argument not allowed for this command
    BAD_MAC = "bad_mac"  # an authenticated command whose MAC does not hold (forged or replayed)


class FrameRejected(FrameError):
    """A frame was refused; ``reason`` says why (for counting), ``frame_id`` which frame."""

    def __init__(self, reason: RejectReason, frame_id: int, detail: str) -> None:
        self.reason = reason
        self.frame_id = frame_id
        self.detail = detail
        super().__init__(f"frame 0x{frame_id:03X}: {reason.value}: {detail}")
