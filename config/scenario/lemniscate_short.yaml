name: lemniscate_short
description: 20 s of the lemniscate, for SIL runs over the buses
duration_s: 20
reference:
  kind: lemniscate
  centre: [0.5, 2.5]
  amplitude_m: 1.5
  period_s: 60
start:
  pose: [1.0, 3.0, 30.0]
  velocity: [0.1, 1.0]
metrics:
  settle_s: 10
  vel_settle_s: 10
  windows_s: [[0, 10], [10, 20]]
