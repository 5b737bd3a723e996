# The paper's robot carrying a payload of +60 % mass and yaw inertia (for mismatch tests).
wheel_radius_m: 0.08
track_width_m: 0.4
com_offset_m: 0.1
mass_kg: 8.0
yaw_inertia_kgm2: 0.08
wheel_mass_kg: 0.1
wheel_inertia_kgm2: 0.0005
friction_nms_per_rad: 0.00625
torque_limit_nm: 2.0
