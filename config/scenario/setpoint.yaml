name: setpoint
description: Positioning to a fixed target with the paper's PD law (Fig. 5-6)
duration_s: 40
kinematic: positioning_pd
reference:
  kind: setpoint
  centre: [0.0, 0.0]
start:
  pose: [2.0, 2.0, 0.0]
  velocity: [0.0, 0.0]
metrics:
  settle_s: 30
  vel_settle_s: 10
alt_starts:
  - {pose: [-2.0, 1.0, 0.0], velocity: [0.0, 0.0]}
  - {pose: [-1.0, -2.0, 90.0], velocity: [0.0, 0.0]}
  - {pose: [2.0, -1.0, 135.0], velocity: [0.0, 0.0]}
  - {pose: [0.0, 3.0, -90.0], velocity: [0.0, 0.0]}
