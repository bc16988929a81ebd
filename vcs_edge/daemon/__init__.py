"""The edge daemon: receive loop, state machine, supervision, state store, events, systemd.

* :mod:`.core` – :class:`Daemon`: frames and clock ticks in, stop/status frames and files out.
* :mod:`.states` – the state machine, one pure :func:`transition` function.
* :mod:`.loop` – :class:`DaemonLoop`: the bus, the receive loop, signals, reconnects, sd_notify.
* :mod:`.supervisor` – rate-limited logs, error-frame classes, reconnect backoff.
* :mod:`.store` – atomic per-profile learned state.
* :mod:`.events` – event files (pre/post windows), retention, the background writer.
* :mod:`.systemd` – sd_notify.

See docs/daemon.md.
"""

from vcs_edge.daemon.core import Daemon
from vcs_edge.daemon.events import EventRecorder, IoWorker
from vcs_edge.daemon.loop import DaemonLoop, open_bus, receive_filters
from vcs_edge.daemon.states import Action, Input, Transition, transition
from vcs_edge.daemon.stop_sender import joint_mask
from vcs_edge.daemon.store import StateStore
from vcs_edge.daemon.systemd import Notifier

__all__ = [
    "Action",
    "Daemon",
    "DaemonLoop",
    "EventRecorder",
    "Input",
    "IoWorker",
    "Notifier",
    "StateStore",
    "Transition",
    "joint_mask",
    "open_bus",
    "receive_filters",
    "transition",
]
