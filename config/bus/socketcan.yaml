# Real hardware (or vcan0): two ODrives on a SocketCAN interface, node IDs 0 and 1.
transport: can
odrive_fw: "0.6"          # "0.5" for boards on fw-v0.5.x (ODrive v3.x)
node_ids: [0, 1]
directions: [1, -1]
lockstep: false
watchdog_timeout_s: 0.1
heartbeat_period_s: 0.1   # the drives' can.heartbeat_rate_ms / 1000; faster = a second sender
encoder_period_s: 0.002   # can.encoder_msg_rate_ms / 1000 on the drives (500 Hz loop)
electrical_poll_s: 0.1    # bus voltage/current and Iq this often (0 = never)
# Limits the daemon sets on the drives when it arms them (Set_Limits): 0 and 0 = the
# boards' own (docs/odrive.md, "Real ODrives": set vel_limit there). Give both or neither;
# current_limit_a must suit the motor.
drive_limits:
  vel_limit_turns_s: 0.0
  current_limit_a: 0.0
can:
  interface: socketcan
  channel: can0
  bitrate: 1000000
  kernel_filters: true    # the kernel passes only our two nodes' frames
  detect_firmware: true   # log the firmware line the drives report
  rx_timestamps: wall     # kernel receive times (time.time() base)
# Only for the SIL target on vcan0 (real drives ignore it): as configured with odrivetool
# for the daemon (docs/odrive.md).
target:
  control_mode: torque
  watchdog_enabled: true
  watchdog_timeout_s: 0.1
  encoder_period_s: 0.0
  vel_limit_turns_s: 10.0
  vel_gain_nm_per_turn_s: 0.5
  vel_integrator_gain_nm_per_turn: 2.0
