name: sinusoid_push
description: Sinusoidal path with two sudden pushes at 50 s and 75 s (Fig. 12-13)
duration_s: 150
reference:
  kind: sinusoid
  centre: [0.0, 0.0]
  amplitude_m: 1.0
  period_s: 30
  speed_m_s: 0.2
start:
  pose: [0.0, 0.0, 46.3]   # on the path, heading along it
  velocity: [0.29, 0.0]     # already moving at the reference speed
events:
  # "10 and 15 Nm/sec" in the paper (unit and channel not given): modelled as sudden
  # 50 ms body force pulses of 10 N and 15 N at the mass centre, diagonal to the heading.
  - {at_s: 50.0, kind: force, magnitude_n: 10.0, direction_deg: 45.0, duration_s: 0.05}
  - {at_s: 75.0, kind: force, magnitude_n: 15.0, direction_deg: -135.0, duration_s: 0.05}
metrics:
  settle_s: 30
  vel_settle_s: 10
  windows_s: [[0, 50], [50, 75], [75, 150]]
  recovery_band_m: 0.05
  recovery_hold_s: 1.0
