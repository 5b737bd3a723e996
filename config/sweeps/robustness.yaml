# Robustness of the RBF controller against the stable PD, with no retuning: 260 robots per
# law (520 runs) on the 20 s lemniscate, each with its own plant, sensors, delay and push.
#   rbfbot sweep robustness            (a local Dask cluster; --scheduler ADDRESS for others)
name: robustness
scenario: lemniscate_short
torque_laws: [rbf, pd]
mode: monte_carlo
samples: 260
seed: 11
chunk: 65
params:
  - {name: mass_scale, low: 0.7, high: 2.5}          # payloads up to +150 %
  - {name: inertia_scale, low: 0.7, high: 2.5}
  - {name: friction_scale, low: 0.5, high: 3.0}
  - {name: wheel_radius_error, low: -0.05, high: 0.05}
  - {name: encoder_counts, values: [1024, 2048, 8192]}
  - {name: encoder_noise_turns_s, low: 0.0, high: 0.01}
  - {name: push_n, low: 0.0, high: 60.0}
  - {name: push_at_s, low: 12.0, high: 16.0}
  - {name: start_offset_m, low: -0.3, high: 0.3}
  - {name: learning_rate, low: 10.0, high: 200.0}
  - {name: delay_periods, values: [0, 1, 2, 3]}         # transport delay, control periods
bars:
  max_rms_err_after_settle_m: 0.05                   # the 5 cm band, RMS after 10 s
  max_peak_torque_nm: 1.9                            # below the 2 Nm saturation
