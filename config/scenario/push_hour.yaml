# One hour of pushes (issue 9, robust adaptation): a sinusoid at 250 Hz with a 50 ms push
# every 40 s from t = 20 s, alternating 20 N to the left and 30 N at -135 deg. With
# sigma = 0 and no weight bound the weights drift under it; with the defaults they stay
# bounded. `rbfbot paper` row 8; `rbfbot scenario push_hour` runs it alone (~50 s).
name: push_hour
duration_s: 3600
control_rate_hz: 250
reference: {kind: sinusoid, centre: [0, 0], amplitude_m: 1.0, period_s: 30, speed_m_s: 0.2}
start: {pose: [0.0, 0.0, 46.3], velocity: [0.29, 0.0]}
output_decimation: 100
metrics: {settle_s: 10, vel_settle_s: 10}
events:
  - {at_s: 20, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 60, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 100, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 140, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 180, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 220, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 260, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 300, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 340, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 380, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 420, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 460, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 500, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 540, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 580, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 620, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 660, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 700, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 740, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 780, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 820, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 860, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 900, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 940, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 980, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1020, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1060, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1100, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1140, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1180, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1220, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1260, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1300, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1340, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1380, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1420, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1460, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1500, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1540, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1580, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1620, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1660, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1700, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1740, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1780, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1820, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1860, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1900, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 1940, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 1980, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2020, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2060, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2100, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2140, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2180, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2220, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2260, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2300, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2340, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2380, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2420, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2460, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2500, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2540, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2580, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2620, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2660, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2700, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2740, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2780, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2820, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2860, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2900, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 2940, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 2980, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 3020, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 3060, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 3100, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 3140, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 3180, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 3220, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 3260, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 3300, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 3340, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 3380, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 3420, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 3460, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
  - {at_s: 3500, kind: force, magnitude_n: 30, direction_deg: -135, duration_s: 0.05}
  - {at_s: 3540, kind: force, magnitude_n: 20, direction_deg: 90, duration_s: 0.05}
