"""Every metric the daemon exports, declared once: name, type, labels and meaning.

The exporter (:mod:`.exporter`), the dashboard and alert rules (``configs/monitoring/``), ``vcs-edge
top`` and the table in docs/daemon.md all take the names from here; a test checks that every
metric a rule, a panel or top queries is one of these.

Naming follows Prometheus's conventions: the ``vcs_edge_`` prefix, the base unit in the name
(``_amperes``, ``_seconds``; ``_ratio`` for a quotient), ``_total`` for counters. Every series
carries the ``robot`` label (``robot.name`` of the YAML); per-joint series also ``joint`` (1-based,
as everywhere else in vcs-edge).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

PREFIX = "vcs_edge_"
DEFAULT_PORT = 9731
"""The documented default port (``metrics.listen: "127.0.0.1:9731"``); one port per robot on a
multi-robot PC: 9731, 9732, ..."""


class Kind(Enum):
    COUNTER = "counter"
    GAUGE = "gauge"
    HISTOGRAM = "histogram"
    INFO = "info"


@dataclass(frozen=True, slots=True)
class Metric:
    name: str
    """Without the ``_total`` (counters) or ``_info`` (info) suffix that the exposition adds."""
    kind: Kind
    help: str
    labels: tuple[str, ...] = ()
    """Besides ``robot``."""

    @property
    def series(self) -> str:
        """The name a query uses (a histogram's have ``_bucket``/``_sum``/``_count`` after it)."""
        if self.kind is Kind.COUNTER:
            return self.name + "_total"
        if self.kind is Kind.INFO:
            return self.name + "_info"
        return self.name


def _m(name: str, kind: Kind, help: str, *labels: str) -> Metric:
    return Metric(PREFIX + name, kind, help, labels)


C, G, H = Kind.COUNTER, Kind.GAUGE, Kind.HISTOGRAM

BUILD = _m(
    "build",
    Kind.INFO,
    "version, detector build (compiled or pure) and config hash",
    "version",
    "build",
    "config_hash",
)
COLLISIONS = _m(
    "collisions", C, "collision trips (protect: stops; muted and observe: recorded only)"
)
STOPS_SENT = _m("stops_sent", C, "stop frames that reached the bus (a stop's first copy)")
STOPS_FAILED = _m("stops_failed", C, "stops whose first copy could not be sent (retried)")
SUSPECT_STOPS = _m("suspect_stops", C, "collision stops within 0.1 s of a conflicting frame")
DETECTOR_RESTARTS = _m(
    "detector_restarts",
    C,
    "detector chain restarts on a gap in an armed robot's samples (then warmup_s untested)",
)
FAULTS = _m("faults", C, "faults by kind (input_loss, bus, internal, foreign_tx)", "kind")
EVENTS = _m(
    "events", C, "event records by kind (collision, muted-collision, would-stop, fault-*)", "kind"
)
DAEMON_STATE = _m("daemon_state", G, "1 for the daemon's current state, 0 for the others", "state")
SENSITIVITY_STATE = _m("sensitivity_state", G, "1 for the learning FSM's current state", "state")
ARMED = _m("armed", G, "1 while the controller reports the robot armed")
MUTED = _m("muted_seconds", C, "seconds spent muted")
MUTE_LEFT = _m("mute_budget_left_seconds", G, "muted seconds still allowed in the mute window")
FRAMES = _m("frames_received", C, "current frames received (decoded or not)")
REJECTED = _m("frames_rejected", C, "frames refused, by reason", "reason")
SAMPLES = _m("samples", C, "paired samples, armed or not (flowing while the robot is powered)")
PROFILE = _m("profile", G, "the active profile")
BIAS_GENERATION = _m("bias_generation", G, "learnings completed (set services) in the profile")
JOURNAL = _m(
    "journal_entries",
    C,
    "event entries sent to the systemd journal, by result (sent, failed)",
    "result",
)
SAVES = _m("state_saves", C, "state-file saves that succeeded")
SAVE_FAILURES = _m("state_save_failures", C, "state-file saves that failed")
LOOP_LATENCY = _m("loop_latency_seconds", H, "receive to end of handling, per received frame")
STOP_LATENCY = _m(
    "stop_latency_seconds", H, "receive of the tripping sample's last frame to its stop frame sent"
)
COLL_IDENT = _m("joint_coll_ident_amperes", G, "the learned Coll_ident (eq. 15)", "joint")
COMMISSIONING = _m(
    "joint_commissioning_coll_ident_amperes",
    G,
    "Coll_ident of the profile's first learning (the wear reference)",
    "joint",
)
APPLIED_BIAS = _m(
    "joint_applied_bias_amperes", G, "the bias S_coll is built on (after guard and floor)", "joint"
)
MODEL_ERROR = _m("joint_model_error_amperes", G, "m̂err at the last sample (eqs. 7-11)", "joint")
RESIDUE = _m("joint_residue_amperes", G, "|R| at the last sample (eq. 1)", "joint")
THRESHOLD = _m("joint_threshold_amperes", G, "S_coll at the last sample (eqs. 4, 17)", "joint")
RATIO = _m(
    "joint_ratio", G, "|R|/S_coll at the last sample (1 trips); the larger of both tests", "joint"
)
PEAK_RATIO = _m(
    "joint_peak_ratio", G, "the largest |R|/S_coll over the last 60 s: the margin", "joint"
)
MOTION = _m("joint_motion_state", G, "1 for the joint's current motion state", "joint", "state")

CATALOGUE: tuple[Metric, ...] = tuple(v for v in list(globals().values()) if isinstance(v, Metric))

LATENCY_BUCKETS_S = (
    1e-5,
    2e-5,
    5e-5,
    1e-4,
    2e-4,
    5e-4,
    1e-3,
    2e-3,
    5e-3,
    1e-2,
    2e-2,
    5e-2,
    0.1,
    0.25,
    1.0,
)
"""Histogram bucket bounds (s) of both latency histograms."""
PEAK_WINDOW_S = 60.0


def series_names() -> frozenset[str]:
    """Every series name an exposition can hold (a query must use one of these)."""
    out: set[str] = set()
    for m in CATALOGUE:
        if m.kind is Kind.HISTOGRAM:
            out.update(m.name + s for s in ("_bucket", "_sum", "_count"))
        else:
            out.add(m.series)
    return frozenset(out)


def markdown_table() -> str:
    """The metric table of docs/daemon.md (a test checks the page against it)."""
    rows = ["| metric | type | labels | meaning |", "| --- | --- | --- | --- |"]
    for m in CATALOGUE:
        name = m.series + ("_bucket/_sum/_count" if m.kind is Kind.HISTOGRAM else "")
        labels = ", ".join(("robot", *m.labels))
        cells = (f"`{name}`", m.kind.value, labels, m.help)
        rows.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(rows)


def _cell(text: str) -> str:
    """``text`` in a table cell: a ``|`` in it (``|R|``) would end the cell."""
    return text.replace("|", "\\|")
