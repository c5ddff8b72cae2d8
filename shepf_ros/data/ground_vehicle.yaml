# Ground vehicle on (nearly) level ground, e.g. the robot_localization test1.bag Husky
# (about 1 m/s, 2.5 Hz SBAS fixes with sigma ~0.8 m). Two modes at constant height: driving
# straight and turning. Modes are data: no guard on the state; each switches to the other
# with a constant probability per step (a = 0.02, b = 0: the guard's L / mu / Sigma are then
# irrelevant placeholders). No datum: the first valid fix becomes the NED origin.
name: ground_vehicle
projection: tangent_plane
dt_nominal: 0.1
modes:
  - {name: STRAIGHT, lateral: heading_hold, vertical: constant_height}
  - {name: TURNING, lateral: turning, vertical: constant_height}
initial_mode: STRAIGHT
transitions:
  - {from: STRAIGHT, to: TURNING, L: [[0, 0, 0, 0]], mu: [0.0], Sigma: [[1.0]], a: 0.02, b: 0.0}
  - {from: TURNING, to: STRAIGHT, L: [[0, 0, 0, 0]], mu: [0.0], Sigma: [[1.0]], a: 0.02, b: 0.0}
imm_rates:
  STRAIGHT: {TURNING: 0.2}
  TURNING: {STRAIGHT: 0.2}
noise:
  P0: [4.0, 4.0, 25.0, 0.5]          # m^2, m^2, m^2, rad^2 (heading from a slow, noisy start)
  Q0: [0.01, 0.01, 0.01, 0.005]      # per 0.1 s step: ~0.3 m/s position and 0.7 rad/s heading jitter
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
