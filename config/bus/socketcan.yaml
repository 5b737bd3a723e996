# Real hardware (or vcan0): two ODrives on a SocketCAN interface, node IDs 0 and 1.
transport: can
node_ids: [0, 1]
directions: [1, -1]
lockstep: false
watchdog_timeout_s: 0.1
can:
  interface: socketcan
  channel: can0
  bitrate: 1000000
