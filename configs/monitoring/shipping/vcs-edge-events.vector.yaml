# Vector: vcs-edge's event entries from the journal to the plant's Loki.
# One entry per event file (vcs_edge/daemon/journal.py); the daemon's other log lines are not
# collected. The journal match (the four MESSAGE_IDs) is checked against a real journald by
# tests/integration/test_journal.py; the rest of this file follows the Vector docs and has not
# been run here.
data_dir: /var/lib/vector

sources:
  vcs_edge_journal:
    type: journald
    current_boot_only: false # an event of the boot before a crash is still shipped
    include_matches:
      MESSAGE_ID:
        - 99c3521f650e4c3fb278ce711d007281 # collision
        - 6c333198ae0b4e24b403be64147b6f32 # would-stop (observe mode)
        - b67322d73a4c47378225296a6eb16525 # muted-collision
        - 03f34b7a99554e2abad95b22b22b081e # fault-*

transforms:
  vcs_edge_events:
    type: filter
    inputs: [vcs_edge_journal]
    condition: >-
      .SYSLOG_IDENTIFIER == "vcs-edge" && exists(.VCS_EVENT_KIND) &&
      starts_with(string(._SYSTEMD_UNIT) ?? "", "vcs-edge@")

sinks:
  plant_loki:
    type: loki
    inputs: [vcs_edge_events]
    endpoint: http://loki.plant.example:3100
    encoding:
      codec: json # the whole entry: VCS_EVENT_FILE, VCS_JOINTS, VCS_META_JSON, ...
    labels:
      job: vcs-edge-events
      robot: "{{ VCS_ROBOT }}"
      kind: "{{ VCS_EVENT_KIND }}"
      host: "{{ host }}"
