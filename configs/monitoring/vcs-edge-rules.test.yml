# Unit tests of vcs-edge-rules.yml: promtool test rules configs/monitoring/vcs-edge-rules.test.yml
#
# One group per alert: robot "a" fires it, the other robots are near misses that must not (a
# firing list names every alert that fires, so a near miss that fired would fail the test), and
# an evaluation before the `for:` has elapsed expects nothing. tests/monitoring checks that every
# alert of the rule file has both kinds of case here.

rule_files:
  - vcs-edge-rules.yml

evaluation_interval: 1m

tests:
  # --- VcsEdgeMonitorDown: a down from 30 s on; b down for 30 s only (a restart).
  - interval: 15s
    input_series:
      - series: 'up{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A"}'
        values: "1 1 0x12"
      - series: 'up{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A"}'
        values: "1 1 0 0 1x10"
    alert_rule_test:
      - eval_time: 1m
        alertname: VcsEdgeMonitorDown
        exp_alerts: []
      - eval_time: 2m
        alertname: VcsEdgeMonitorDown
        exp_alerts:
          - exp_labels:
              severity: critical
              job: vcs-edge
              instance: pc1:9731
              robot: a
              cell: cell-1
              line: line-A
            exp_annotations:
              summary: "vcs-edge of a is not scraped (pc1:9731)"
              description: >-
                Prometheus cannot scrape the vcs-edge exporter of a (cell-1, line-A) for 1 min:
                the daemon is stopped, its PC is down or the network is. While it is down nobody
                knows whether the robot is monitored.
              runbook: >-
                systemctl status vcs-edge@<robot> on the controller PC (a crash loop, exit code
                in docs/daemon.md); then the PC and the network; metrics.listen must be an
                address the Prometheus server reaches.

  # --- VcsEdgeNotArmedWhileWorking: a: samples at 250/s, not armed; b: samples, armed;
  # c: not armed and no samples (drives off, nothing to monitor).
  - interval: 15s
    input_series:
      - series: 'vcs_edge_samples_total{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A"}'
        values: "0+3750x40"
      - series: 'vcs_edge_armed{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A"}'
        values: "0x40"
      - series: 'vcs_edge_samples_total{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A"}'
        values: "0+3750x40"
      - series: 'vcs_edge_armed{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A"}'
        values: "1x40"
      - series: 'vcs_edge_samples_total{job="vcs-edge", instance="pc2:9731", robot="c", cell="cell-2", line="line-A"}'
        values: "1000x40"
      - series: 'vcs_edge_armed{job="vcs-edge", instance="pc2:9731", robot="c", cell="cell-2", line="line-A"}'
        values: "0x40"
    alert_rule_test:
      - eval_time: 4m
        alertname: VcsEdgeNotArmedWhileWorking
        exp_alerts: []
      - eval_time: 6m
        alertname: VcsEdgeNotArmedWhileWorking
        exp_alerts:
          - exp_labels:
              severity: warning
              job: vcs-edge
              instance: pc1:9731
              robot: a
              cell: cell-1
              line: line-A
            exp_annotations:
              summary: "a: samples flow but vcs-edge does not see it armed"
              description: >-
                Paired samples keep arriving from the controller of a, yet vcs-edge has counted
                the robot not armed for 5 min. Unarmed samples are not given to the detector, so
                if the drives are in fact on, the robot moves without collision detection. A
                robot standing with its drives off does not need this alert: check which one it
                is.
              runbook: >-
                Is the robot working? Then check the Armed signal: its DBC mapping and the
                controller's status frame (candump); "vcs-edge top" shows armed=0 while moving.
                A robot deliberately left with its drives off: silence the alert.

  # --- VcsEdgeFault: a in FAULT from 30 s on; b in FAULT for 15 s, then reset.
  - interval: 15s
    input_series:
      - series: 'vcs_edge_daemon_state{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A", state="FAULT"}'
        values: "0 0 1x12"
      - series: 'vcs_edge_daemon_state{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A", state="MONITORING"}'
        values: "1 1 0x12"
      - series: 'vcs_edge_daemon_state{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A", state="FAULT"}'
        values: "0 0 1 0x11"
      - series: 'vcs_edge_daemon_state{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A", state="MONITORING"}'
        values: "1 1 0 1x11"
    alert_rule_test:
      - eval_time: 1m
        alertname: VcsEdgeFault
        exp_alerts: []
      - eval_time: 2m
        alertname: VcsEdgeFault
        exp_alerts:
          - exp_labels:
              severity: critical
              job: vcs-edge
              instance: pc1:9731
              robot: a
              cell: cell-1
              line: line-A
              state: FAULT
            exp_annotations:
              summary: "vcs-edge of a is in FAULT"
              description: >-
                The daemon of a (cell-1, line-A) has been in FAULT for 1 min (input loss, bus
                fault, internal error or a foreign transmitter). FAULT latches: the robot stays
                stopped (reaction stop) or runs unmonitored (reaction report) until a person
                resets it.
              runbook: >-
                The kind is in vcs_edge_faults_total{kind=...} and the fault-* event file
                (vcs-edge events); fix the cause (cabling, bus load, a second node sending our
                IDs), then vcs-edge command reset.

  # --- VcsEdgeJointWear (samples every minute over 3 days): a J2 at 140 % from 29 h on (the day's minimum passes
  # 130 % at 53 h, + the 1 h `for`); a J1 at 125 %; a J3 at 150 % for 12 h only (a collision's
  # braking learned, then relearned: never a whole day); b J2 without a commissioning value (0).
  - interval: 1m
    input_series:
      - series: 'vcs_edge_joint_coll_ident_amperes{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A", joint="1"}'
        values: "1.25x4400"
      - series: 'vcs_edge_joint_commissioning_coll_ident_amperes{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A", joint="1"}'
        values: "1x4400"
      - series: 'vcs_edge_joint_coll_ident_amperes{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A", joint="2"}'
        values: "1x1740 1.4x2660"
      - series: 'vcs_edge_joint_commissioning_coll_ident_amperes{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A", joint="2"}'
        values: "1x4400"
      - series: 'vcs_edge_joint_coll_ident_amperes{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A", joint="3"}'
        values: "2x1140 3x660 2x2600"
      - series: 'vcs_edge_joint_commissioning_coll_ident_amperes{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A", joint="3"}'
        values: "2x4400"
      - series: 'vcs_edge_joint_coll_ident_amperes{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A", joint="2"}'
        values: "0.5x4400"
      - series: 'vcs_edge_joint_commissioning_coll_ident_amperes{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A", joint="2"}'
        values: "0x4400"
    alert_rule_test:
      - eval_time: 30h
        alertname: VcsEdgeJointWear
        exp_alerts: []
      - eval_time: 52h
        alertname: VcsEdgeJointWear
        exp_alerts: []
      - eval_time: 72h
        alertname: VcsEdgeJointWear
        exp_alerts:
          - exp_labels:
              severity: warning
              job: vcs-edge
              instance: pc1:9731
              robot: a
              cell: cell-1
              line: line-A
              joint: "2"
            exp_annotations:
              summary: "a joint 2: Coll_ident up by more than 30 %"
              description: >-
                The learned Coll_ident of joint 2 of a has stayed at or above 140% of its
                commissioning value for a day (threshold 130 %, i.e. up by more than X = 30 %):
                the joint's friction has grown (gearbox wear, lubrication, a changed tool or
                payload), and the threshold S_coll with it.
              runbook: >-
                Look at the bias trend panel (weeks): a slow rise is wear, a step is a change
                (payload, tool, new profile). Plan maintenance of the joint; after it,
                commission the profile again so that the reference is the repaired joint.

  # --- VcsEdgeFalseStopRate: a stops 4 times in 4 min; b 3 times (at the limit, not over).
  - interval: 1m
    input_series:
      - series: 'vcs_edge_stops_sent_total{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A"}'
        values: "0x10 1 2 3 4 4x110"
      - series: 'vcs_edge_stops_sent_total{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A"}'
        values: "0x10 1 2 3 3x111"
    alert_rule_test:
      - eval_time: 9m
        alertname: VcsEdgeFalseStopRate
        exp_alerts: []
      - eval_time: 30m
        alertname: VcsEdgeFalseStopRate
        exp_alerts:
          - exp_labels:
              severity: warning
              job: vcs-edge
              instance: pc1:9731
              robot: a
              cell: cell-1
              line: line-A
            exp_annotations:
              summary: "a: 4 stops in 1 h"
              description: >-
                vcs-edge stopped a more than 3 times in the last hour. The controller does not
                say which stops were false; a rate like this is usually false stops (a threshold
                too tight for the work cycle), not collisions.
              runbook: >-
                Read the collision events (vcs-edge events) and the per-joint margin panel:
                which joint trips, on which motion; ask the cell whether there were contacts.
                False: run a learning (ADAPT_REQ) on the real cycle; suspect stops point at
                frame conflicts.
      - eval_time: 2h
        alertname: VcsEdgeFalseStopRate
        exp_alerts: []

  # --- VcsEdgeStopSendFailed: a fails one stop at 5 min; b never.
  - interval: 1m
    input_series:
      - series: 'vcs_edge_stops_failed_total{job="vcs-edge", instance="pc1:9731", robot="a", cell="cell-1", line="line-A"}'
        values: "0x5 1x30"
      - series: 'vcs_edge_stops_failed_total{job="vcs-edge", instance="pc1:9732", robot="b", cell="cell-1", line="line-A"}'
        values: "0x35"
    alert_rule_test:
      - eval_time: 3m
        alertname: VcsEdgeStopSendFailed
        exp_alerts: []
      - eval_time: 10m
        alertname: VcsEdgeStopSendFailed
        exp_alerts:
          - exp_labels:
              severity: critical
              job: vcs-edge
              instance: pc1:9731
              robot: a
              cell: cell-1
              line: line-A
            exp_annotations:
              summary: "a: a stop frame could not be sent"
              description: >-
                In the last 10 min the first copy of a stop of a could not be sent to the bus
                (it was retried). The stop path is the safety function: a bus that refuses it
                may also refuse the next one.
              runbook: >-
                Check the CAN interface (ip -details -statistics link show can0: bus-off, tx
                errors, queue full), the bus load and the cabling; the daemon log has the send
                errors (send_failures in the STATUS= line).
      - eval_time: 20m
        alertname: VcsEdgeStopSendFailed
        exp_alerts: []
