# Prometheus alert rules of vcs-edge (issue 13). Metric names: vcs_edge/metrics/catalogue.py.
# Every alert has a unit test in vcs-edge-rules.test.yml (one series that fires it, one that must
# not); tests/monitoring checks that, runs promtool and checks the names against the catalogue.
#
# Joins: both sides of a binary operation below come from the same scrape target, so they carry
# the same labels (robot, joint where per joint, instance, job, cell, line): the default
# one-to-one matching on all labels is the right join, and the alert keeps every label (an
# `on (...)` clause would drop cell and line from the result).
#
# Counters: increase() sees a stop only if the series existed (at 0) before it; the exporter
# creates every counter at 0 at start for that reason.
#
# Runbooks: docs/daemon.md, "Alerts".

groups:
  - name: vcs-edge
    rules:
      - alert: VcsEdgeMonitorDown
        expr: up{job="vcs-edge"} == 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "vcs-edge of {{ $labels.robot }} is not scraped ({{ $labels.instance }})"
          description: >-
            Prometheus cannot scrape the vcs-edge exporter of {{ $labels.robot }}
            ({{ $labels.cell }}, {{ $labels.line }}) for 1 min: the daemon is stopped, its PC is
            down or the network is. While it is down nobody knows whether the robot is monitored.
          runbook: >-
            systemctl status vcs-edge@<robot> on the controller PC (a crash loop, exit code in
            docs/daemon.md); then the PC and the network; metrics.listen must be an address the
            Prometheus server reaches.

      - alert: VcsEdgeNotArmedWhileWorking
        expr: rate(vcs_edge_samples_total[1m]) > 0 and vcs_edge_armed == 0
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.robot }}: samples flow but vcs-edge does not see it armed"
          description: >-
            Paired samples keep arriving from the controller of {{ $labels.robot }}, yet
            vcs-edge has counted the robot not armed for 5 min. Unarmed samples are not given to
            the detector, so if the drives are in fact on, the robot moves without collision
            detection. A robot standing with its drives off does not need this alert: check which
            one it is.
          runbook: >-
            Is the robot working? Then check the Armed signal: its DBC mapping and the
            controller's status frame (candump); "vcs-edge top" shows armed=0 while moving.
            A robot deliberately left with its drives off: silence the alert.

      - alert: VcsEdgeFault
        expr: vcs_edge_daemon_state{state="FAULT"} == 1
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "vcs-edge of {{ $labels.robot }} is in FAULT"
          description: >-
            The daemon of {{ $labels.robot }} ({{ $labels.cell }}, {{ $labels.line }}) has been
            in FAULT for 1 min (input loss, bus fault, internal error or a foreign transmitter).
            FAULT latches: the robot stays stopped (reaction stop) or runs unmonitored (reaction
            report) until a person resets it.
          runbook: >-
            The kind is in vcs_edge_faults_total{kind=...} and the fault-* event file
            (vcs-edge events); fix the cause (cabling, bus load, a second node sending our IDs),
            then vcs-edge command reset.

      - alert: VcsEdgeJointWear
        # The day's lowest value: one event learned into Coll_ident (the braking after a
        # collision raises it on the other joints, a heavy part once) does not fire it; wear,
        # which stays, does.
        expr: >-
          min_over_time(vcs_edge_joint_coll_ident_amperes[1d])
          / vcs_edge_joint_commissioning_coll_ident_amperes > 1.3
          and vcs_edge_joint_commissioning_coll_ident_amperes > 0
        for: 1h
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.robot }} joint {{ $labels.joint }}: Coll_ident up by more than 30 %"
          description: >-
            The learned Coll_ident of joint {{ $labels.joint }} of {{ $labels.robot }} has
            stayed at or above {{ $value | humanizePercentage }} of its commissioning value for
            a day (threshold 130 %, i.e. up by more than X = 30 %): the joint's friction has
            grown (gearbox wear, lubrication, a changed tool or payload), and the threshold
            S_coll with it.
          runbook: >-
            Look at the bias trend panel (weeks): a slow rise is wear, a step is a change
            (payload, tool, new profile). Plan maintenance of the joint; after it, commission
            the profile again so that the reference is the repaired joint.

      - alert: VcsEdgeFalseStopRate
        expr: increase(vcs_edge_stops_sent_total[1h]) > 3
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.robot }}: {{ $value | humanize }} stops in 1 h"
          description: >-
            vcs-edge stopped {{ $labels.robot }} more than 3 times in the last hour. The
            controller does not say which stops were false; a rate like this is usually false
            stops (a threshold too tight for the work cycle), not collisions.
          runbook: >-
            Read the collision events (vcs-edge events) and the per-joint margin panel: which
            joint trips, on which motion; ask the cell whether there were contacts. False: run
            a learning (ADAPT_REQ) on the real cycle; suspect stops point at frame conflicts.

      - alert: VcsEdgeStopSendFailed
        expr: increase(vcs_edge_stops_failed_total[10m]) > 0
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.robot }}: a stop frame could not be sent"
          description: >-
            In the last 10 min the first copy of a stop of {{ $labels.robot }} could not be
            sent to the bus (it was retried). The stop path is the safety function: a bus that
            refuses it may also refuse the next one.
          runbook: >-
            Check the CAN interface (ip -details -statistics link show can0: bus-off, tx
            errors, queue full), the bus load and the cabling; the daemon log has the send
            errors (send_failures in the STATUS= line).
