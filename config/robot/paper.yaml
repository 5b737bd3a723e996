# The paper's robot (Section VI.A). r is the wheel RADIUS; see docs/paper.md.
wheel_radius_m: 0.08
track_width_m: 0.4
com_offset_m: 0.1          # d: mass centre ahead of the axle centre
mass_kg: 5.0
yaw_inertia_kgm2: 0.05     # I_A of eq. (9): yaw inertia about the mass centre
wheel_mass_kg: 0.1         # m0: not used by the equations (I0 covers the wheels)
wheel_inertia_kgm2: 0.0005 # I0
friction_nms_per_rad: 0.00625  # K1 = 0.5 A
torque_limit_nm: 2.0
