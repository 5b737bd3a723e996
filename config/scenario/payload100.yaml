name: payload100
description: Lemniscate with a payload of +100 % mass and yaw inertia (5 kg, 0.05 kg m^2) added at 60 s, no retuning
duration_s: 120
reference:
  kind: lemniscate
  centre: [0.5, 2.5]
  amplitude_m: 1.5
  period_s: 60
start:
  pose: [1.0, 3.0, 30.0]
  velocity: [0.1, 1.0]
events:
  - {at_s: 60.0, kind: payload, mass_kg: 5.0, inertia_kgm2: 0.05}
metrics:
  settle_s: 30
  vel_settle_s: 10
  windows_s: [[30, 60], [60, 70], [70, 120]]
