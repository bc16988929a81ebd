# vcs-edge robot config: a generic 6-axis arm (the simulator's NS 12-class arm, `vcs-edge
# simulate --arm ns12`), on the default protocol of configs/vcs_edge.dbc.
# Every key is explained in docs/configuration.md; `vcs-edge check-config FILE` validates it.
format: 1

robot:
  name: ns12
  joints: 6
  mode: protect              # protect: send stop frames; observe: log and record only

bus:
  interface: socketcan       # any python-can interface (socketcan, pcan, kvaser, virtual, ...)
  channel: can0
  bitrate: 1000000           # socketcan: set by systemd-networkd (systemd/80-can0.network)

dbc: vcs_edge.dbc            # relative to this file

signals:
  layout: default            # VCS_MeasCurrent*/VCS_FfCurrent*, cycle counter, Armed, CycleStart
  signs: [1, 1, 1, 1, 1, 1]  # -1 flips a joint whose drive counts the other way round

pairing:
  max_open: 2
  max_age_s: 0.005
  resync_gap_s: 0.02
  fault_after: 5             # consecutive incomplete cycles = input-loss fault

protocol:
  stop: {message: VCS_Stop, repeats: 3, interval_s: 0.002}
  status: {message: VCS_Status, rate_hz: 20}
  counters: {message: VCS_StatusCounters, rate_hz: 1}
  command: {message: VCS_Command, max_counter_delta: 3}
  profiles: 8

detector:
  preset: default
  filter_cutoff_hz: 15.0
  coll_bias0_a: [1.0, 1.0, 1.0, 0.5, 0.5, 0.3]
  coll_bias_floor_a: 0.15
  alpha: 1.05
  learning_cycles: 3
  warmup_s: 0.5

supervision:
  input_timeout_s: 0.05      # no complete sample this long while armed = FAULT_INPUT_LOSS
  input_loss_reaction: stop
  bus_fault_reaction: stop
  internal_fault_reaction: stop
  mute_max_s: 60
  reconnect_min_s: 0.1
  reconnect_max_s: 5.0
  error_frames_fault: 0
  log_interval_s: 10

state:
  # dir defaults to $STATE_DIRECTORY (set by systemd's StateDirectory=) or /var/lib/vcs-edge/NAME
  save_interval_s: 60

events:
  max_mb: 100
  pre_s: 2.0
  post_s: 0.5
  rearm_s: 0.5
