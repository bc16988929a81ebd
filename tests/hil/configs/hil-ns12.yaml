# The HIL suite's robot: the simulator's NS 12-class 6-axis arm (`vcs-edge simulate --arm ns12`)
# on the default protocol (configs/vcs_edge.dbc), as `configs/ns12.yaml`, with the timing keys
# loosened for the emulated guest of tests/hil/run, where everything runs about 11x slower than
# on a controller PC and a process can stall for tens of milliseconds. The detector keys are the
# product's (configs/ns12.yaml), so what is detected here is what the product detects; the one
# exception is the timing key max_gap_s (a stalled sender restarts the signal chain).
#
# tests/hil/daemon_rig.py writes one copy per test (state and event directories in the test's
# tmp_path, the interface under test, per-test overrides); `vcs-edge check-config` accepts this
# file as it is.
format: 1

robot:
  name: hil-ns12
  joints: 6
  mode: protect

bus:
  interface: socketcan
  channel: vcan0

dbc: ../../../configs/vcs_edge.dbc

signals:
  layout: default

pairing:
  max_open: 2
  max_age_s: 0.03            # 3 control periods at the CI robot rate of 100 Hz (product: 5 ms at 1 kHz)
  resync_gap_s: 0.1          # below 32 periods (the 6-bit counter's half range) at 100 Hz
  fault_after: 10

protocol:
  stop: {message: VCS_Stop, repeats: 3, interval_s: 0.002}
  status: {message: VCS_Status, rate_hz: 20}
  counters: {message: VCS_StatusCounters, rate_hz: 4}
  command: {message: VCS_Command, max_counter_delta: 3}
  profiles: 8

detector:
  filter_cutoff_hz: 15.0
  coll_bias0_a: [1.0, 1.0, 1.0, 0.5, 0.5, 0.3]
  coll_bias_floor_a: 0.15
  alpha: 1.05
  learning_cycles: 3
  warmup_s: 0.5
  # product 0.1 s. The emulated sim-bridge (MuJoCo at a third of real time) and canplayer stall
  # for 0.1-0.3 s under load; with 0.1 s each stall restarted the chain and its 0.5 s warm-up,
  # and the contact fell in a warm-up (no stop). Replayed offline with such stalls (10 % of the
  # cycles 120 ms late, 20 % lost), 0.5 s detects every contact the product config detects
  # without stalls, and nothing before the contact.
  max_gap_s: 0.5

supervision:
  input_timeout_s: 2.0       # product 0.05 s; a cangen -g 0 flood in the TCG guest starved the robot's canplayer for 0.51 s
  input_loss_reaction: stop
  bus_fault_reaction: stop
  internal_fault_reaction: stop
  mute_max_s: 60
  reconnect_min_s: 0.1
  reconnect_max_s: 1.0
  error_frames_fault: 0
  log_interval_s: 10

state:
  dir: state
  save_interval_s: 60

events:
  dir: events
  max_mb: 20
  pre_s: 2.0
  post_s: 0.5
  rearm_s: 0.5
