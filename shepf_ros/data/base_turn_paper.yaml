# The paper's own settings (Aerospace 2024, 11, 413, section 3.2), kept as a preset so that its
# Table 3 comparison stays reproducible: the 4-state model (n, e, d, psi; no bias states, no
# turn-rate state), the great-circle projection (eqs. 27-31), the velocity used only as an
# input (its direction does not measure psi), Q0 = diag(1, 1, 1, 0.005) per 0.1 s step and
# R0 = diag(0.005, 0.005, 1), forgetting factor b = 0.9. The default model is base_turn.yaml
# (docs/design.md says why, with the numbers).
#
# Q0 per 0.1 s step becomes model-error densities per second (Q0 / 0.1). The paper's eq. 12
# (sampling each particle's continuous state from its SR-UKF posterior, weighted with the
# transition prior) is not run: the particle method here carries the mode history and keeps
# each particle's Gaussian (core/rbpf.py says why; on the first core, eq. 12 collapsed the
# weights onto one particle at the first fixes).
name: base_turn_paper
datum: {lat_deg: 29.3, lon_deg: 90.9, h_m: 3567.5}
projection: great_circle
dt_nominal: 0.1
states: {turn_rate: false, velocity_bias: false, baro_bias: false}
track_measurement: false
modes:
  - {name: HH_CH, lateral: heading_hold, vertical: constant_height}   # m1
  - {name: TN_CH, lateral: turning, vertical: constant_height}        # m2 (unused)
  - {name: HH_DT, lateral: heading_hold, vertical: descent}           # m3
  - {name: TN_DT, lateral: turning, vertical: descent}                # m4
initial_mode: HH_DT
terminal_modes: [HH_CH]
unused_modes: [TN_CH]
transitions:
  - {from: HH_DT, to: TN_DT, L: [[0, 0, 1, 0], [0, 0, 0, -1]], mu: [-2239.767, -108.127],
     Sigma: [[9.278116, 0.0], [0.0, 3.467044]], a: 0.0, b: 1.0}
  - {from: TN_DT, to: HH_DT, L: [[0, 0, 1, 0], [0, 0, 0, -1]], mu: [-2084.072, -274.845],
     Sigma: [[6.431296, 0.0], [0.0, 1.923769]], a: 0.0, b: 1.0}
  - {from: HH_DT, to: HH_CH, L: [[0, 0, 1, 0]], mu: [-1783.758], Sigma: [[2.732409]], a: 0.0, b: 1.0}
imm_rates:
  HH_DT: {TN_DT: 0.005, HH_CH: 0.005}
  TN_DT: {HH_DT: 0.005}
noise:
  P0: {position: [25.0, 25.0, 25.0], psi: 0.001}
  velocity_var: [0.0, 0.0, 0.0]      # the paper's Q0 is all model error
  R0: [0.005, 0.005, 1.0]
  R0_baro: 1.0
  process: {horizontal: 10.0, vertical: 10.0, level: 10.0, heading_hold: 0.05, turning: 0.05}
filter:
  alpha: 1.0
  beta: 2.0
  kappa: 0.0
  forgetting_factor: 0.9             # the paper's b
  mode_epsilon: 1.0e-6
  resampling: optimal
