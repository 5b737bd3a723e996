# SIL over a pty serial link in the ODrive ASCII protocol (checksums on).
transport: serial
node_ids: [0, 1]          # axis numbers on the serial link: right, left
directions: [1, -1]
lockstep: true
watchdog_timeout_s: 0.1
serial:
  port: ""                # rbfbot sil fills in the pty the SIL target opened
  baudrate: 921600
  checksums: true
target:
  watchdog_timeout_s: 0.1
