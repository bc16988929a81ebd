"""The Grafana dashboard of a fleet of robots, built in code with grafana-foundation-sdk.

The panels are declared once, as data (:data:`PANELS`: title, PromQL, unit, description), so that
the tests can check every query's metric names against the catalogue and run every query against a
real Prometheus; the builder below only turns them into Grafana's JSON model. The JSON under
``configs/monitoring/grafana/`` is this module's export, never edited by hand (a test fails when it
is stale)::

    python -m vcs_edge.metrics.dashboard > configs/monitoring/grafana/vcs-edge-fleet.json

Grafana variables in the queries: ``$robot`` only (``label_values(vcs_edge_build_info, robot)``,
multi-select, "All" = ``.*``); ranges are fixed (``[5m]``, ``[8h]``...) so that a query means the
same in Grafana, in an alert and in a test. The data source is the ``datasource`` variable, which
defaults to the uid that ``configs/monitoring/grafana/provisioning.yml`` provisions.

The SDK is needed only to regenerate the export (the ``test`` extra): importing :data:`PANELS`
does not import it.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from grafana_foundation_sdk.cog.builder import Builder
    from grafana_foundation_sdk.models.dashboard import Dashboard, DataSourceRef, Panel

UID = "vcs-edge-fleet"
TITLE = "vcs-edge: robot fleet"
DATASOURCE_UID = "vcs-edge-prometheus"
"""The uid provisioning.yml gives the Prometheus data source (the ``datasource`` default)."""
ROBOT = 'robot=~"$robot"'
"""The selector every query carries: the dashboard's ``robot`` variable (multi, All = ``.*``)."""
WEAR_LIMIT = 1.3
"""Coll_ident / commissioning Coll_ident above which VcsEdgeJointWear fires (vcs-edge-rules.yml)."""
STOPS_PER_HOUR_LIMIT = 3
"""Stops in 1 h above which VcsEdgeFalseStopRate fires (vcs-edge-rules.yml)."""

Kind = Literal["timeseries", "stat", "table"]


@dataclass(frozen=True, slots=True)
class PanelSpec:
    """One panel: what it queries and shows. ``queries[i]`` is drawn with ``legends[i]``."""

    row: str
    title: str
    queries: tuple[str, ...]
    legends: tuple[str, ...]
    unit: str
    description: str
    kind: Kind = "timeseries"
    width: int = 8
    thresholds: tuple[tuple[float, str], ...] = ()
    """(value, colour) steps above the green base; a time series draws them as dashed lines."""
    value_texts: tuple[tuple[str, str, str], ...] = ()
    """(value, text, colour): value mappings of a stat (``up``: 1 → UP)."""
    name_colours: tuple[tuple[str, str], ...] = ()
    """(regexp on the series name, colour): a stat coloured by the label its name shows."""
    time_from: str = ""
    """A relative-time override (the bias trend is read over weeks, not over the shift)."""

    def __post_init__(self) -> None:
        if not self.queries or len(self.legends) != len(self.queries):
            raise ValueError(f"{self.title}: one legend per query, at least one query")


_STATE_COLOURS = (
    (".*FAULT$", "red"),
    (".*COLLISION$", "orange"),
    (".*MUTED$", "yellow"),
    (".*(MONITORING|LEARNING)$", "green"),
    (".*(IDLE|STARTING)$", "blue"),
)


def _monitored(
    title: str,
    query: str,
    description: str,
    *,
    legend: str = "{{robot}}",
    value_texts: tuple[tuple[str, str, str], ...] = (),
    name_colours: tuple[tuple[str, str], ...] = (),
) -> PanelSpec:
    """A stat of the first row, "Is every robot monitored?": one query, one value per robot."""
    return PanelSpec(
        "Is every robot monitored?",
        title,
        (query,),
        (legend,),
        "none",
        description,
        kind="stat",
        value_texts=value_texts,
        name_colours=name_colours,
    )


PANELS: tuple[PanelSpec, ...] = (
    _monitored(
        "Monitor up",
        f'up{{job="vcs-edge", {ROBOT}}}',
        "Prometheus's scrape of each daemon's exporter: DOWN means the robot is not monitored "
        "(daemon stopped, PC down, network). Alert: VcsEdgeMonitorDown.",
        value_texts=(("1", "UP", "green"), ("0", "DOWN", "red")),
    ),
    _monitored(
        "Armed",
        f"vcs_edge_armed{{{ROBOT}}}",
        "The controller's Armed signal (drives on). Unarmed, the detector is not fed. Alert: "
        "VcsEdgeNotArmedWhileWorking.",
        value_texts=(("1", "armed", "green"), ("0", "not armed", "blue")),
    ),
    _monitored(
        "Daemon state",
        f"vcs_edge_daemon_state{{{ROBOT}}} == 1",
        "The daemon's state (docs/daemon.md, States). FAULT and COLLISION latch until a person "
        "resets. Alert: VcsEdgeFault.",
        legend="{{robot}} {{state}}",
        name_colours=_STATE_COLOURS,
    ),
    PanelSpec(
        "Stops",
        "Stops per shift (8 h)",
        (f"increase(vcs_edge_stops_sent_total{{{ROBOT}}}[8h])",),
        ("{{robot}}",),
        "short",
        "Stop frames that reached the bus over the last 8 h (one shift), per robot.",
    ),
    PanelSpec(
        "Stops",
        "False-stop suspects",
        (
            f"increase(vcs_edge_stops_sent_total{{{ROBOT}}}[1h])",
            f"increase(vcs_edge_suspect_stops_total{{{ROBOT}}}[1h])",
        ),
        ("{{robot}} stops/h", "{{robot}} suspect stops/h"),
        "short",
        "The controller does not say which stops were false, so: the stop rate per robot and "
        "hour (a robot out of line with its peers or its own history is suspect; alert "
        f"VcsEdgeFalseStopRate above {STOPS_PER_HOUR_LIMIT}/h), and the stops that came within "
        "0.1 s of a conflicting frame (a second transmitter or a spoofed frame).",
        thresholds=((STOPS_PER_HOUR_LIMIT, "red"),),
    ),
    PanelSpec(
        "Stops",
        "Stop frames failed",
        (f"increase(vcs_edge_stops_failed_total{{{ROBOT}}}[10m])",),
        ("{{robot}}",),
        "short",
        "Stops whose first copy could not be sent (retried). Any is a bus problem on a safety "
        "path. Alert: VcsEdgeStopSendFailed.",
        thresholds=((1, "red"),),
    ),
    PanelSpec(
        "Latency",
        "Stop latency p99",
        (
            "histogram_quantile(0.99, sum by (le, robot) "
            f"(rate(vcs_edge_stop_latency_seconds_bucket{{{ROBOT}}}[1h])))",
        ),
        ("{{robot}}",),
        "s",
        "99th percentile of receive-of-the-tripping-frame to stop-frame-sent, over 1 h (stops are "
        "rare: a 5 min window would be empty most of the time). Bucket resolution: "
        "catalogue.LATENCY_BUCKETS_S.",
        width=12,
    ),
    PanelSpec(
        "Latency",
        "Loop latency p99",
        (
            "histogram_quantile(0.99, sum by (le, robot) "
            f"(rate(vcs_edge_loop_latency_seconds_bucket{{{ROBOT}}}[5m])))",
        ),
        ("{{robot}}",),
        "s",
        "99th percentile of receive to end of handling, per received frame, over 5 min. A rising "
        "p99 on one PC: CPU contention or a slow disk (state saves, event files).",
        width=12,
    ),
    PanelSpec(
        "Input and faults",
        "Samples per second",
        (f"rate(vcs_edge_samples_total{{{ROBOT}}}[1m])",),
        ("{{robot}}",),
        "cps",
        "Paired samples per second: the control-cycle rate while the robot works, 0 when the "
        "controller sends nothing.",
    ),
    PanelSpec(
        "Input and faults",
        "Faults by kind",
        (f"increase(vcs_edge_faults_total{{{ROBOT}}}[1h])",),
        ("{{robot}} {{kind}}",),
        "short",
        "Faults per hour by kind (input_loss, bus, internal, foreign_tx).",
    ),
    PanelSpec(
        "Input and faults",
        "Frames rejected by reason",
        (f"rate(vcs_edge_frames_rejected_total{{{ROBOT}}}[5m])",),
        ("{{robot}} {{reason}}",),
        "cps",
        "Frames refused per second, by reason: a steady rate points at the DBC, the wiring or a "
        "second transmitter.",
    ),
    PanelSpec(
        "Margin and wear",
        "Per-joint margin (peak |R|/S_coll over 60 s)",
        (f"vcs_edge_joint_peak_ratio{{{ROBOT}}}",),
        ("{{robot}} J{{joint}}",),
        "percentunit",
        "The largest |R|/S_coll of each joint over the last 60 s: 100 % trips. A joint that "
        "lives near 100 % in normal work is where false stops come from.",
        width=24,
        thresholds=((0.8, "orange"), (1.0, "red")),
    ),
    PanelSpec(
        "Margin and wear",
        "Learned Coll_ident (bias trend)",
        (f"vcs_edge_joint_coll_ident_amperes{{{ROBOT}}}",),
        ("{{robot}} J{{joint}}",),
        "amp",
        "The learned Coll_ident per joint over 30 days: a slow rise is friction growing "
        "(gearbox wear, lubrication).",
        width=12,
        time_from="30d",
    ),
    PanelSpec(
        "Margin and wear",
        "Coll_ident / commissioning value",
        (
            f"vcs_edge_joint_coll_ident_amperes{{{ROBOT}}}"
            f" / vcs_edge_joint_commissioning_coll_ident_amperes{{{ROBOT}}}",
        ),
        ("{{robot}} J{{joint}}",),
        "percentunit",
        "The learned Coll_ident against the profile's first learning, over 30 days. Alert "
        f"VcsEdgeJointWear above {WEAR_LIMIT:.0%} (up by more than {WEAR_LIMIT - 1:.0%}).",
        width=12,
        thresholds=((WEAR_LIMIT, "red"),),
        time_from="30d",
    ),
    PanelSpec(
        "Build and configuration",
        "Daemon build per robot",
        (f"vcs_edge_build_info{{{ROBOT}}}",),
        ("",),
        "none",
        "Version, detector build (compiled or pure) and config hash per robot: a robot whose "
        "config hash differs from its peers' runs a config nobody meant.",
        kind="table",
        width=24,
    ),
)


def _datasource() -> DataSourceRef:
    from grafana_foundation_sdk.models.dashboard import DataSourceRef

    return DataSourceRef(type_val="prometheus", uid="${datasource}")


def _panel(spec: PanelSpec, panel_id: int) -> Builder[Panel]:
    """The SDK builder of one panel (stat, table or time series)."""
    from grafana_foundation_sdk.builders import common, prometheus, stat, table, timeseries
    from grafana_foundation_sdk.builders import dashboard as gd
    from grafana_foundation_sdk.models import common as cm
    from grafana_foundation_sdk.models import dashboard as dm
    from grafana_foundation_sdk.models.prometheus import PromQueryFormat

    p: stat.Panel | table.Panel | timeseries.Panel
    if spec.kind == "stat":
        p = (
            stat.Panel()
            .height(5)
            .color_mode(cm.BigValueColorMode.BACKGROUND)
            .graph_mode(cm.BigValueGraphMode.NONE)
            .reduce_options(common.ReduceDataOptions().calcs(["lastNotNull"]))
        )
        if spec.name_colours:
            p = p.text_mode(cm.BigValueTextMode.NAME)
        for pattern, colour in spec.name_colours:
            fixed = {"mode": "fixed", "fixedColor": colour}
            p = p.override_by_regexp(pattern, [dm.DynamicConfigValue("color", fixed)])
        if spec.value_texts:
            options = {v: dm.ValueMappingResult(text=t, color=c) for v, t, c in spec.value_texts}
            p = p.mappings([dm.ValueMap(options)])
    elif spec.kind == "table":
        hidden = {"Time": True, "Value": True, "__name__": True}
        p = table.Panel().height(6)
        p = p.with_transformation(
            dm.DataTransformerConfig("organize", options={"excludeByName": hidden})
        )
    else:
        p = (
            timeseries.Panel()
            .height(8)
            .fill_opacity(10)
            .tooltip(
                common.VizTooltipOptions()
                .mode(cm.TooltipDisplayMode.MULTI)
                .sort(cm.SortOrder.DESCENDING)
            )
            .legend(
                common.VizLegendOptions()
                .display_mode(cm.LegendDisplayMode.TABLE)
                .placement(cm.LegendPlacement.BOTTOM)
                .show_legend(True)
                .calcs(["lastNotNull", "max"])
            )
        )
        if spec.thresholds:
            p = p.thresholds_style(
                common.GraphThresholdsStyleConfig().mode(cm.GraphTresholdsStyleMode.DASHED)
            )
    if spec.thresholds:
        steps = [dm.Threshold(None, "green")] + [dm.Threshold(v, c) for v, c in spec.thresholds]
        p = p.thresholds(gd.ThresholdsConfig().mode(dm.ThresholdsMode.ABSOLUTE).steps(steps))
    if spec.time_from:
        p = p.time_from(spec.time_from)
    p = (
        p.id(panel_id)
        .title(spec.title)
        .description(spec.description)
        .unit(spec.unit)
        .span(spec.width)
    )
    p = p.datasource(_datasource())
    for i, (expr, legend) in enumerate(zip(spec.queries, spec.legends, strict=True)):
        q = prometheus.Dataquery().expr(expr).ref_id(chr(ord("A") + i)).datasource(_datasource())
        if spec.kind == "table":
            q = q.instant().format(PromQueryFormat.TABLE)
        else:
            q = q.legend_format(legend)
        p = p.with_target(q)
    return p


def build() -> Dashboard:
    """The dashboard model: the two variables, then each row of :data:`PANELS` in order."""
    from grafana_foundation_sdk.builders import dashboard as gd
    from grafana_foundation_sdk.models import dashboard as dm

    datasource = (
        gd.DatasourceVariable("datasource")
        .label("Prometheus")
        .type("prometheus")
        .current(dm.VariableOption(text="Prometheus (vcs-edge)", value=DATASOURCE_UID))
    )
    robot = (
        gd.QueryVariable("robot")
        .label("Robot")
        .datasource(_datasource())
        .query("label_values(vcs_edge_build_info, robot)")
        .refresh(dm.VariableRefresh.ON_TIME_RANGE_CHANGED)
        .sort(dm.VariableSort.ALPHABETICAL_ASC)
        .multi(True)
        .include_all(True)
        .all_value(".*")
        .current(dm.VariableOption(text="All", value="$__all"))
    )
    d = (
        gd.Dashboard(TITLE)
        .uid(UID)
        .description("vcs-edge virtual collision sensors of a plant: stops, margin, wear, health.")
        .tags(["vcs-edge"])
        .time("now-24h", "now")
        .refresh("1m")
        .tooltip(dm.DashboardCursorSync.CROSSHAIR)
        .with_variable(datasource)
        .with_variable(robot)
    )
    row = None
    ids = iter(range(1, 1000))  # Grafana wants unique panel ids; rows count as panels
    for spec in PANELS:
        if spec.row != row:
            row = spec.row
            d = d.with_row(gd.Row(row).id(next(ids)))
        d = d.with_panel(_panel(spec, next(ids)))
    return d.build()


def to_json() -> str:
    """The export: sorted keys, 2-space indent, no timestamps (a rebuild is byte-identical)."""
    from grafana_foundation_sdk.cog.encoder import JSONEncoder

    return json.dumps(build(), cls=JSONEncoder, sort_keys=True, indent=2) + "\n"


def main() -> None:
    sys.stdout.write(to_json())


if __name__ == "__main__":
    main()
