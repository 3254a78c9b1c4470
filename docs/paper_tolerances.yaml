# ptp-drake design --tolerances: the paper's misalignment tolerances (docs/layouts.md, "Designing a layout").
# The large-misalignment scenario's errors (config/scenario.py, Section 9.0.4) as half-widths of a uniform box
# around the nominal sensor.
scenario: large-misalignment
features: points
law: constant
translation: [0.06, 0.004, 0.01]    # m, cross translation per axis
rpy_deg: [1.0, 1.0, 7.0]            # deg, cross roll, pitch, yaw
direction_deg: 0.5                  # deg, each laser about X and Y of L
intrinsics: [0.03, 0.03, 0.01, 0.01]  # K_u, K_v, U_0, V_0 (eq. 68)
distortion: []                      # the estimated lens's coefficients (5 or 8 half-widths); empty: known lens
noise: 0.5                          # px
max_tilt: 20.0                      # deg, start tilt uniform in +-20 on each Appendix A angle
distance: []                        # [A, B] m; empty: the scenario's 1.05 m
surface_radius: []                  # [A, B] m: a sphere of curvature_samples radii in the range; empty: the plane
runs: 200                           # per evaluation (the same draws for every layout)
seed: 0
verify_runs: 400                    # per layout, Drake route
bounds:                             # [low, high] of ring_layout's parameters (low == high: fixed)
  n_lasers: [3, 6]
  radius: [0.06, 0.2]
  aspect: [0.5, 1.0]
  rotation_deg: [0.0, 180.0]
  slant_deg: [-15.0, 15.0]
  central: [0, 1]
