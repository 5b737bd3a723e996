name: circle
description: Circle of 1 m radius, 40 s period
duration_s: 60
reference:
  kind: circle
  centre: [0.0, 0.0]
  amplitude_m: 1.0
  period_s: 40
start:
  pose: [0.0, 0.0, 0.0]
  velocity: [0.0, 0.0]
metrics:
  settle_s: 20
  vel_settle_s: 10
