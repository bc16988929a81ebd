"""A candump log's lines through decode → pair → detect, in compiled code (issue 14).

Nearly every line of a robot's log is a current frame: :class:`CandumpFeeder` parses it
(:func:`~vcs_edge.replay.candump_line.parse_data_frame`) and hands its fields to
:meth:`~vcs_edge.pipeline.Pipeline.feed_frame` without leaving compiled code, and yields only
what the replay must see: each completed cycle's :class:`~vcs_edge.pipeline.Step`, the
:class:`LoggedFrame` of a frame the replay reads itself (a command, the daemon's own frames), and
every other non-blank line as its text, for python-can to parse (remote, FD, error frames and
anything unusual: their message, or their exception, is python-can's).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from vcs_edge.pipeline import Pipeline, Step
from vcs_edge.replay.candump_line import LoggedFrame, parse_data_frame


class CandumpFeeder:
    def __init__(self, pipeline: Pipeline, special: set[tuple[int, bool]]) -> None:
        self.pipeline = pipeline
        self.special = special
        """``(frame_id, is_extended)`` of the frames yielded as :class:`LoggedFrame`."""
        self.fed = 0
        """Data frames given to the pipeline."""

    def items(self, lines: Iterable[str]) -> Iterator[Step | LoggedFrame | str]:
        pipe = self.pipeline
        special = self.special
        for line in lines:
            frame = parse_data_frame(line)
            if frame is None:
                if line and not line.isspace():  # python-can skips blank lines
                    yield line
            elif (frame.can_id, frame.is_extended) in special:
                yield frame
            else:
                self.fed += 1
                step = pipe.feed_frame(frame.can_id, frame.is_extended, frame.data, frame.t)
                if step is not None:
                    yield step
