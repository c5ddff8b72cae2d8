# Base-turn approach of the paper (Aerospace 2024, 11, 413, section 3.1, Tables 1-2),
# read as in DESIGN.md section 3. Guard rows act on (n, e, d [m], psi [deg]); the datum is
# the VOR/IAF with h0 = aerodrome elevation 3567.5 m, so -d is height above the aerodrome.
# The datum's latitude/longitude are illustrative (the paper does not give them).
name: base_turn
datum: {lat_deg: 29.3, lon_deg: 90.9, h_m: 3567.5}
# The paper's great-circle projection (eqs. 27-31): its d is exactly h0 - h, so the guards'
# heights and the constant-height / descent sub-models mean what they say 40 km out. In the
# tangent plane a level aircraft 40 km from the datum has d changing by ~0.75 m/s at 120 m/s
# and sits ~125 m "below" its height, which would move every height guard.
projection: great_circle
dt_nominal: 0.1
modes:
  - {name: HH_CH, lateral: heading_hold, vertical: constant_height}   # m1
  - {name: TN_CH, lateral: turning, vertical: constant_height}        # m2 (unused here)
  - {name: HH_DT, lateral: heading_hold, vertical: descent}           # m3
  - {name: TN_DT, lateral: turning, vertical: descent}                # m4
initial_mode: HH_DT
transitions:
  - from: HH_DT   # m3 -> m4 at WPT1: height and azimuth fall below the waypoint's
    to: TN_DT
    L: [[0, 0, 1, 0], [0, 0, 0, -1]]
    mu: [-2239.767, -108.127]
    Sigma: [[9.278116, 0.0], [0.0, 3.467044]]     # diag(3.046^2, 1.862^2)
    a: 0.0
    b: 1.0
  - from: TN_DT   # m4 -> m3 at WPT2
    to: HH_DT
    L: [[0, 0, 1, 0], [0, 0, 0, -1]]
    mu: [-2084.072, -274.845]
    Sigma: [[6.431296, 0.0], [0.0, 1.923769]]     # diag(2.536^2, 1.387^2)
    a: 0.0
    b: 1.0
  - from: HH_DT   # m3 -> m1 at level-off
    to: HH_CH
    L: [[0, 0, 1, 0]]
    mu: [-1783.758]
    Sigma: [[2.732409]]                           # 1.653^2
    a: 0.0
    b: 1.0
# Constant switching rates [1/s] for the IMM baseline only (the paper gives none): the same
# allowed transitions as Table 2, each at 1/200 s, i.e. about one switch per procedure leg.
imm_rates:
  HH_DT: {TN_DT: 0.005, HH_CH: 0.005}
  TN_DT: {HH_DT: 0.005}
noise:
  P0: [25.0, 25.0, 25.0, 0.001]       # m^2, m^2, m^2, rad^2 (psi starts from the velocity track)
  Q0: [1.0, 1.0, 1.0, 0.005]          # paper section 3.2, per 0.1 s step
  R0: [0.005, 0.005, 1.0]             # paper section 3.2, m^2 (north, east, up)
  q_min: [1.0e-3, 1.0e-3, 1.0e-3, 1.0e-7]    # floors of the adaptive Q (per step)
  r_min: [0.25, 0.25, 0.25]               # m^2: no GNSS or baro is better than 0.5 m (1 sigma)
  r_max: [100.0, 100.0, 100.0, 25.0]      # m^2: a fix worse than 10 m, or a baro altitude worse than 5 m, is not usable
filter:
  alpha: 1.0
  beta: 2.0
  kappa: 0.0
  forgetting_factor: 0.9              # paper: b = 0.9
  resample_threshold: 0.5             # resample when N_eff < 0.5 N
  resampling: systematic
  mode_epsilon: 1.0e-6                # modes with a smaller predicted probability are skipped
  importance_prior: predictive        # prior density of the weights (hybrid.py docstring)
  adapt_after: 10                     # measurement updates before Q and R adapt (1 / (1 - b))
  spread_fraction: 0.5                # share of a particle's posterior covariance moved into the cloud
  adapt_q: false                      # adapt R only; true adapts Q too, as the paper (hybrid.py docstring)
