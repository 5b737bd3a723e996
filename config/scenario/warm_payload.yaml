name: warm_payload
description: >-
  The robot carries a payload (+60 % mass and yaw inertia) from the start, which starts on
  the lemniscate at its speed: a warm start against a cold one, with nothing to hide the
  network's contribution (no start offset for the kinematic law to absorb).
duration_s: 60
reference:
  kind: lemniscate
  centre: [0.5, 2.5]
  amplitude_m: 1.5
  period_s: 60
robot: paper
true_robot: paper_payload60
start:
  pose: [0.5, 2.5, 45.0]          # the reference at t = 0, heading along it
  velocity: [0.2221441469, 0.0]   # its speed there
metrics:
  settle_s: 10
  vel_settle_s: 0
  windows_s: [[0, 10]]
