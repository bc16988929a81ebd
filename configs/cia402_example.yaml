# vcs-edge robot config: six CANopen CiA 402 drives (nodes 1..6), configs/cia402_example.dbc.
#
# Measured current: TPDO1 of each drive carries 0x6078 "current actual value" in ‰ of the
# drive's rated current 0x6075, so scale = rated_current_A / 1000 (12.5 A rated -> 0.0125).
# Feedforward: the controller's torque offset 0x60B2 in RPDO2 of each drive, in ‰ of the rated
# torque 0x6076; read as ‰ of rated current (linear torque constant), same scale. If the
# controller sends its feedforward currents in a frame of its own instead, map that frame's
# signals here (message/signal/scale) - nothing else changes.
# A negative scale flips a joint whose drive counts the other way round (joint 3 here).
# No cycle counter on CANopen PDOs: frames are paired by a time window after SYNC.
format: 1

robot:
  name: cia402-arm
  joints: 6
  mode: protect

bus:
  interface: socketcan
  channel: can0
  bitrate: 1000000

dbc: cia402_example.dbc

signals:
  layout: explicit
  joints:
    - measured: {message: Drive1_TPDO1, signal: CurrentActual, scale: 0.0125}
      feedforward: {message: Drive1_RPDO2, signal: TorqueOffset, scale: 0.0125}
    - measured: {message: Drive2_TPDO1, signal: CurrentActual, scale: 0.0125}
      feedforward: {message: Drive2_RPDO2, signal: TorqueOffset, scale: 0.0125}
    - measured: {message: Drive3_TPDO1, signal: CurrentActual, scale: -0.008}
      feedforward: {message: Drive3_RPDO2, signal: TorqueOffset, scale: -0.008}
    - measured: {message: Drive4_TPDO1, signal: CurrentActual, scale: 0.0042}
      feedforward: {message: Drive4_RPDO2, signal: TorqueOffset, scale: 0.0042}
    - measured: {message: Drive5_TPDO1, signal: CurrentActual, scale: 0.0027}
      feedforward: {message: Drive5_RPDO2, signal: TorqueOffset, scale: 0.0027}
    - measured: {message: Drive6_TPDO1, signal: CurrentActual, scale: 0.0027}
      feedforward: {message: Drive6_RPDO2, signal: TorqueOffset, scale: 0.0027}
  armed: {message: Controller_State, signal: Armed}
  cycle_start: {message: Controller_State, signal: CycleStart}

pairing:
  window_s: 0.0008           # burst < window < period - burst, at 500 Hz (2 ms SYNC period)
  fault_after: 5

protocol:
  stop: {repeats: 3, interval_s: 0.002}
  status: {rate_hz: 20}
  profiles: 8

detector:
  coll_bias0_a: [1.0, 1.0, 0.8, 0.4, 0.3, 0.3]
  max_gap_s: 0.1

supervision:
  input_timeout_s: 0.1       # 500 Hz cycle: 50 lost cycles
  mute_max_s: 30

state:
  save_interval_s: 60

events:
  max_mb: 50
