# Control daemon for SIL over CAN (python-can-remote, see config/bus/can_remote.yaml), at
# 500 Hz in lockstep with the SIL target, paced on the wall clock so that it can be watched.
#   terminal 1: rbfbot sim --bus can --scenario lemniscate --rate-hz 500 --start-bus-server
#   terminal 2: rbfbot run --config sil
#   terminal 3: rbfbot monitor --config sil
# Real time instead of lockstep: add --realtime to the target and set timing: realtime.
scenario: lemniscate          # robot, controller, start pose and the reference followed
task: follow                  # follow | hold
rate_hz: 500                  # the target must run at the same rate (--rate-hz 500)
bus: can_remote
transport: ""                 # "" = the bus file's (can); inprocess = no bus at all
timing: bus                   # bus (the file says lockstep) | lockstep | realtime
lockstep_clock: wall          # wall = paced at rate_hz | simulated = as fast as possible
weights_dir: out/sil/weights  # checkpoint store (relative to the current directory)
checkpoint_interval_s: 30
keep_generations: 5
warm_start: true
command_socket: ""            # "" = $XDG_RUNTIME_DIR/rbfbot/command.sock or /tmp/rbfbot-$UID/
telemetry_socket: ""
socket_group: ""              # "" = owner only (0600); a group name = 0660 for that group
telemetry_rate_hz: 20
rms_window_s: 1.0
rms_trend_len: 60
run_log: out/sil/runlog.f64   # full-rate log; "" = off
can_log: ""                   # e.g. out/sil/can.asc: CAN traffic via python-can's logger
run_for_s: 0                  # 0 = until SIGTERM / SIGINT
lockstep_timeout_s: 1.0
exit_on_safe_stop: false
realtime:
  sched_fifo_priority: 0      # 1..99 to run SCHED_FIFO (needs CAP_SYS_NICE); 0 = off
  cpu_affinity: []
  mlockall: false
  gc_freeze: true
  gc_slack_us: 500
  spin_us: 200
safety:
  heartbeat_timeout_s: 0.25   # the SIL target sends heartbeats every 0.1 s
  feedback_stale_periods: 5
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
