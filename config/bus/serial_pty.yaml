# SIL over a pty serial link in the ODrive ASCII protocol (checksums on).
transport: serial
odrive_fw: "0.6"
node_ids: [0, 1]          # axis numbers on the serial link: right, left
directions: [1, -1]
lockstep: true
watchdog_timeout_s: 0.1
electrical_poll_s: 0.1    # vbus_voltage, ibus and Iq this often (0 = never)
# Set on the drives when the daemon arms them (CAN Set_Limits; serial: w axisN...), so
# that a drive's own torque-mode velocity limiter, |tau| <= (vel_limit - |vel|) vel_gain,
# does not cut the torque the controller commands (a factory ODrive: vel_limit 2 turns/s).
# 66 A x 8.27/270 Nm/A = 2 Nm, the emulated motor's torque_lim. 0 and 0 = leave them.
drive_limits:
  vel_limit_turns_s: 10.0
  current_limit_a: 66.0
serial:
  port: ""                # rbfbot sil fills in the pty the SIL target opened
  baudrate: 921600
  checksums: true
# The emulated drives, configured the way the daemon needs (see can_remote.yaml).
target:
  control_mode: torque
  watchdog_enabled: true
  watchdog_timeout_s: 0.1
  vel_limit_turns_s: 10.0
  vel_gain_nm_per_turn_s: 0.5
  vel_integrator_gain_nm_per_turn: 2.0
  require_checksums: true # stricter than the firmware: the daemon always sends them
