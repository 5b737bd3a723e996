# Control daemon on a robot computer: two ODrives on SocketCAN can0, real time, 500 Hz.
# Installed as /etc/rbfbot/robot.yaml by deploy/rbfbot.service (see README, "Running on a
# robot"). Paths are absolute: systemd gives the daemon /var/lib/rbfbot and /run/rbfbot.
scenario: lemniscate          # robot and controller files, start pose; the plant is real
task: hold                    # hold the start pose until `rbfbot ctl goto/follow`
rate_hz: 500
bus: socketcan                # config/bus/socketcan.yaml: can0, node IDs [0, 1]
timing: realtime
weights_dir: /var/lib/rbfbot/weights
checkpoint_interval_s: 60
keep_generations: 5
warm_start: true
command_socket: /run/rbfbot/command.sock
telemetry_socket: /run/rbfbot/telemetry.sock
socket_group: ""              # e.g. rbfbot: members of that group may use ctl and monitor
telemetry_rate_hz: 20
run_log: ""                   # full-rate log on request, e.g. /var/lib/rbfbot/run.f64
can_log: ""                   # e.g. /var/lib/rbfbot/can.asc (python-can's logger)
exit_on_safe_stop: false      # stay up after a fault, so that the monitor shows why
realtime:
  sched_fifo_priority: 80     # needs LimitRTPRIO / CAP_SYS_NICE (the unit grants both)
  cpu_affinity: [1]           # keep CPU 0 for the kernel and the CAN interrupts
  mlockall: true              # needs LimitMEMLOCK=infinity / CAP_IPC_LOCK
  gc_freeze: true
  gc_slack_us: 500
  spin_us: 200
safety:
  heartbeat_timeout_s: 0.25   # ODrive default heartbeat: 100 ms
  feedback_stale_periods: 5   # needs encoder_msg_rate_ms <= 2 at 500 Hz
  feedback_frozen_count: 50
  feedback_frozen_min_torque_nm: 0.02
  max_consecutive_overruns: 5
  frame_rate_margin: 0.5     # a node's heartbeats/estimates up to 50 % faster than the bus
  frame_rate_burst: 4        # file's periods (+4 early) over 0.5 s; beyond: second_source
  frame_rate_window_s: 0.5
  bus_voltage_min_v: 8.0     # DC bus plausible within [min, max] V
  bus_voltage_max_v: 60.0
  torque_constant_nm_per_a: 0.0306  # 8.27 / KV (270 KV)
  current_margin: 1.5        # |Iq| <= 1.5 x torque limit / torque constant
  max_bus_errors: 0
  require_closed_loop: true
  closed_loop_state: 8
  recovery: none              # none | rearm
  rearm_delay_s: 1.0
  max_rearms: 3
