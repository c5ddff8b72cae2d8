# Ground vehicle, e.g. the robot_localization test1.bag Husky (about 1 m/s on a parking lot,
# 2.5 Hz SBAS fixes with sigma ~0.8 m horizontal, ~1.8 m vertical). Two modes: driving straight
# and turning. Their vertical sub-model is "descent", i.e. d follows the vertical velocity
# input (signed: climb or descent), because the GNSS height of this recording wanders by tens
# of metres (-28 to +14 m) while the horizontal track is good; a constant-height model would
# fight that drift and have its fixes gated. Modes are data: there is no guard on the state,
# each mode switches to the other with a constant probability per step (a = 0.02, b = 0; the
# guard's L / mu / Sigma are then placeholders). No datum: the first valid fix is the origin.
name: ground_vehicle
projection: tangent_plane
dt_nominal: 0.1
modes:
  - {name: STRAIGHT, lateral: heading_hold, vertical: descent}
  - {name: TURNING, lateral: turning, vertical: descent}
initial_mode: STRAIGHT
transitions:
  - {from: STRAIGHT, to: TURNING, L: [[0, 0, 0, 0]], mu: [0.0], Sigma: [[1.0]], a: 0.02, b: 0.0}
  - {from: TURNING, to: STRAIGHT, L: [[0, 0, 0, 0]], mu: [0.0], Sigma: [[1.0]], a: 0.02, b: 0.0}
imm_rates:                           # 1/s, for the constant-rate IMM baseline
  STRAIGHT: {TURNING: 0.2}
  TURNING: {STRAIGHT: 0.2}
noise:
  P0: [4.0, 4.0, 25.0, 0.5]          # m^2, m^2, m^2, rad^2 (heading from a slow, noisy start)
  Q0: [0.01, 0.01, 0.01, 0.005]      # per 0.1 s step
  R0: [0.81, 0.81, 3.24]             # m^2 (north, east, up), the bag's NavSatFix covariance
  q_min: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-5]
  r_min: [0.1, 0.1, 0.5]
filter:
  alpha: 1.0
  beta: 2.0
  kappa: 0.0
  forgetting_factor: 0.9
  resample_threshold: 0.5
  resampling: systematic
  mode_epsilon: 1.0e-6
