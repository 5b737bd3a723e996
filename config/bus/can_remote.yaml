# SIL over CAN: python-can-remote server (127.0.0.1 only) hosting a python-can virtual bus.
transport: can
odrive_fw: "0.6"          # ODrive firmware line of the drives: "0.6" or "0.5"
node_ids: [0, 1]          # right, left
directions: [1, -1]       # the left motor is mirrored
lockstep: true
watchdog_timeout_s: 0.1
heartbeat_period_s: 0.1   # the drives' can.heartbeat_rate_ms / 1000; faster = a second sender
encoder_period_s: 0.0     # one per control period (the target: encoder_period_s 0)
electrical_poll_s: 0.1    # bus voltage/current and Iq this often (0 = never)
# Set on the drives when the daemon arms them (CAN Set_Limits; serial: w axisN...), so
# that a drive's own torque-mode velocity limiter, |tau| <= (vel_limit - |vel|) vel_gain,
# does not cut the torque the controller commands (a factory ODrive: vel_limit 2 turns/s).
# 66 A x 8.27/270 Nm/A = 2 Nm, the emulated motor's torque_lim. 0 and 0 = leave them.
drive_limits:
  vel_limit_turns_s: 10.0
  current_limit_a: 66.0
can:
  interface: remote
  channel: auto             # the bus rbfbot sim --start-bus-server announces (a free port)
  bitrate: 1000000
  remote_server_port: 0   # rbfbot sil picks a free port and rewrites the channel
  rx_timestamps: wall     # frames are stamped with python-can's receive time
# The emulated drives, configured the way the daemon needs a board (real drives ignore
# this section; a bare `rbfbot sim` uses factory settings instead).
target:
  control_mode: torque
  watchdog_enabled: true
  watchdog_timeout_s: 0.1
  heartbeat_period_s: 0.1
  encoder_period_s: 0.0   # one encoder estimate per control period
  vel_limit_turns_s: 10.0
  vel_gain_nm_per_turn_s: 0.5
  vel_integrator_gain_nm_per_turn: 2.0
  transport_delay_s: 0.0
