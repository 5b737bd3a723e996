# Controller gains. Paper values where the paper gives them (Section VI.A/B);
# the RBF network's centres, widths, learning rate and initial weights are ours.
kinematic: kanayama          # kanayama | positioning_pd
torque: rbf                  # rbf | pd | ct
xd_dot_tau_s: 0.02           # filter of X_d' (s)
positioning_pd:              # eq. (4)-(6)
  ks: 0.21
  kth: 0.6
  ksd: 0.01
  kthd: 0.01
  deriv_tau_s: 0.02
  stop_radius_m: 0.01
kanayama:
  kx: 1.0
  ky: 8.0
  kth: 3.0
rbf:                         # eq. (12)-(22)
  gain_k: [1.5, 1.5]         # K
  centres:                   # (v m/s, w rad/s), six units
    - [-0.3, -1.0]
    - [0.0, -1.0]
    - [0.3, -1.0]
    - [-0.3, 1.0]
    - [0.0, 1.0]
    - [0.3, 1.0]
  widths: [0.3, 1.0]         # Gaussian widths per input (m/s, rad/s)
  learning_rate: 50.0        # F = learning_rate * I
  initial_weight: 0.0
  sigma: 0.002               # sigma-modification W' = -F (phi e^T + sigma W) (0 = off)
  weight_bound: 10.0         # projection of W onto |W|_F <= bound (0 = off)
  paper_sign: false          # true = the paper's printed (diverging) update sign
  # Learnt input gain (beyond the paper, docs/paper.md "Learning the input gain"):
  # U = Bu^-1 (diag(rho) (X_d' - W^T phi) + K e), rho = effective mass and yaw inertia
  # over the nominal robot's, projected on [gain_min, gain_max]; false = the nominal Bu.
  gain_adapt: true           # false = the paper's nominal Bu (the drives must deliver the
                             # commanded torque: bus file drive_limits, docs/odrive.md)
  # How rho is learnt: identifier = least squares on the filtered plant (the default),
  # gradient = rho' = gamma e (X_d' - W^T phi) (gain_rate_*, gain_gate_* below).
  gain_law: identifier       # identifier | gradient
  gain_min: 0.5              # projection bounds on rho (ratios to the nominal robot)
  gain_max: 3.0
  gain_id_tau_s: 0.5         # filter F = 1/(tau s + 1) of both sides of the plant (s)
  gain_id_forget_s: 5.0      # forgetting time constant of the least squares (s)
  gain_id_excitation_v_m_s2: 0.004   # rho_v taken only with this RMS excitation (m/s^2)
  gain_id_excitation_w_rad_s2: 0.004 # ... rho_w (rad/s^2)
  gain_id_gate_v_m_s: 0.05   # identifier data only while |e_v| < this (0 = always)
  gain_id_gate_w_rad_s: 0.2  # ... and |e_w| < this (0 = always)
  gain_rate_v: 2000.0        # gradient law: gamma_v, s^2/m^2
  gain_rate_w: 200.0         # gradient law: gamma_w, s^2/rad^2
  gain_gate_v_m_s: 0.01      # gradient law: rho adapts only while |e_v| < this (0 = always)
  gain_gate_w_rad_s: 0.03    # ... and |e_w| < this (0 = always)
pd:                          # dynamic PD baseline, Section VI.B
  form: stable               # stable | literal (literal is unstable, see docs/paper.md)
  kv: 0.8
  kvd: 0.53
  kw: 0.2
  kwd: 0.01
  deriv_tau_s: 0.02
ct:
  gain_k: [1.5, 1.5]
limits:
  torque_nm: 0.0             # 0 = the robot file's torque_limit_nm
  wheel_speed_rad_s: 15.0
  accel_m_s2: 0.0
