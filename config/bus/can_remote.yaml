# SIL over CAN: python-can-remote server (127.0.0.1 only) hosting a python-can virtual bus.
transport: can
node_ids: [0, 1]          # right, left
directions: [1, -1]       # the left motor is mirrored
lockstep: true
watchdog_timeout_s: 0.1
can:
  interface: remote
  channel: ws://127.0.0.1:54701/
  bitrate: 1000000
  remote_server_port: 0   # rbfbot sil picks a free port and rewrites the channel
target:
  watchdog_timeout_s: 0.1
  heartbeat_period_s: 0.1
  encoder_period_s: 0.0
  transport_delay_s: 0.0
