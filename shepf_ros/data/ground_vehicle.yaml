# Ground vehicle, e.g. the robot_localization test1.bag Husky (about 1 m/s on a parking lot,
# 2.5 Hz SBAS fixes with sigma ~0.8 m horizontal, ~1.8 m vertical, wheel-odometry velocity).
# Two modes: driving straight and turning, each switching to the other with a constant
# probability per step (a = 0.02, b = 0: the guard's L / mu / Sigma are then placeholders).
# Their vertical sub-model follows the vertical velocity input (signed), because the GNSS
# height of this recording wanders by tens of metres (-28 to +14 m) while the horizontal
# track is good. No datum: the first valid fix is the origin. The track row is off: at ~1 m/s
# the direction of a wheel-odometry velocity says little about the ground track.
name: ground_vehicle
projection: tangent_plane
dt_nominal: 0.1
states: {turn_rate: false, velocity_bias: false, baro_bias: false}
track_measurement: false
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
  P0: {position: [4.0, 4.0, 25.0], psi: 0.5}   # heading from a slow, noisy start
  velocity_var: [0.01, 0.01, 0.01]   # m^2/s^2: wheel odometry, ~0.1 m/s
  R0: [0.81, 0.81, 3.24]             # m^2 (north, east, up), the bag's NavSatFix covariance
  process: {horizontal: 0.05, vertical: 0.1, level: 0.1, heading_hold: 0.05, turning: 0.05}
filter:
  alpha: 1.0
  beta: 2.0
  kappa: 0.0
  forgetting_factor: 0.99
  mode_epsilon: 1.0e-6
  resampling: optimal
