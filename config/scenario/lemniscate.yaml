name: lemniscate
description: Gerono lemniscate from the paper's start pose (Fig. 9-11)
duration_s: 120
reference:
  kind: lemniscate
  centre: [0.5, 2.5]
  amplitude_m: 1.5
  period_s: 60
start:
  pose: [1.0, 3.0, 30.0]
  velocity: [0.1, 1.0]
metrics:
  settle_s: 30
  vel_settle_s: 10
  windows_s: [[0, 10], [10, 30], [30, 120]]
