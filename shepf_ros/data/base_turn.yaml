# Base-turn approach of the paper (Aerospace 2024, 11, 413, section 3.1, Tables 1-2), read as in
# docs/design.md. The guards' mu are Table 1's means (the heights and azimuths measured at the
# switches); the paper's text prints values 2-3 m lower with no reason given (kept in
# base_turn_paper.yaml). With the printed level-off value an aircraft that levels at Table 1's
# 1786.758 m never crosses the guard: the SR-UKF never switched to HH_CH, the ASR-UPF 35 s late. Guard rows act on (n, e, down [m], psi [deg]); "down" is the geodetic depth
# below the datum, h0 - h, and the datum is the VOR/IAF with h0 = the aerodrome elevation
# 3567.5 m, so -down is the height above the aerodrome, 40 km out as at the datum.
# The datum's latitude/longitude are illustrative (the paper does not give them).
name: base_turn
datum: {lat_deg: 29.3, lon_deg: 90.9, h_m: 3567.5}
projection: tangent_plane            # the exact WGS-84 tangent plane, NED at the datum (map_ned)
dt_nominal: 0.1
states: {turn_rate: true, velocity_bias: true, baro_bias: true}
track_measurement: true              # the velocity sample's direction also measures psi (and an IMU the turn rate)
modes:
  - {name: HH_CH, lateral: heading_hold, vertical: constant_height}   # m1
  - {name: TN_CH, lateral: turning, vertical: constant_height}        # m2 (unused by the procedure)
  - {name: HH_DT, lateral: heading_hold, vertical: descent}           # m3
  - {name: TN_DT, lateral: turning, vertical: descent}                # m4
initial_mode: HH_DT
terminal_modes: [HH_CH]              # the procedure ends level at the FAF
unused_modes: [TN_CH]                # defined by the paper, never entered by the procedure (Table 2)
transitions:
  - from: HH_DT   # m3 -> m4 at WPT1: height and azimuth fall below the waypoint's
    to: TN_DT
    L: [[0, 0, 1, 0], [0, 0, 0, -1]]
    mu: [-2241.767, -108.127]               # Table 1: WPT1 H, eta
    Sigma: [[9.278116, 0.0], [0.0, 3.467044]]     # diag(3.046^2, 1.862^2)
    a: 0.0
    b: 1.0
  - from: TN_DT   # m4 -> m3 at WPT2
    to: HH_DT
    L: [[0, 0, 1, 0], [0, 0, 0, -1]]
    mu: [-2086.072, -274.845]               # Table 1: WPT2 H, eta
    Sigma: [[6.431296, 0.0], [0.0, 1.923769]]     # diag(2.536^2, 1.387^2)
    a: 0.0
    b: 1.0
  - from: HH_DT   # m3 -> m1 at level-off
    to: HH_CH
    L: [[0, 0, 1, 0]]
    mu: [-1786.758]                         # Table 1: level-flight H
    Sigma: [[2.732409]]                           # 1.653^2
    a: 0.0
    b: 1.0
# Constant switching rates [1/s] for the IMM baseline only (the paper gives none): the same
# allowed transitions as Table 2, each at 1/200 s, i.e. about one switch per procedure leg.
imm_rates:
  HH_DT: {TN_DT: 0.005, HH_CH: 0.005}
  TN_DT: {HH_DT: 0.005}
noise:
  P0: {position: [25.0, 25.0, 25.0], psi: 0.01, turn_rate: 3.0e-3, velocity_bias: [0.01, 0.01, 0.01],
       baro_bias: 1.0e4}
  velocity_var: [0.01, 0.01, 0.01]   # m^2/s^2 per sample: GNSS/INS ground velocity, 0.1 m/s
  acceleration_var: 0.0025           # m^2/s^4 per sample: IMU acceleration, 0.05 m/s^2
  R0: [9.0, 9.0, 25.0]               # m^2 (north, east, up): a 3 m / 5 m GNSS fix
  R0_baro: 4.0                       # m^2: 2 m barometric altitude noise
  process:                           # model error beyond the inputs' noise, per second
    horizontal: 1.0e-4               # m^2/s
    vertical: 1.0e-4                 # m^2/s (descent modes)
    level: 1.0e-4                    # m^2/s (constant-height modes: an autopilot holds the height)
    heading_hold: 1.0e-6             # rad^2/s: straight legs wander by ~0.06 deg/s^0.5
    turning: 1.0e-5                  # rad^2/s
    turn_rate: 1.0e-6                # rad^2/s^3: the turn rate wanders by ~0.06 deg/s per s^0.5
    velocity_bias: 1.0e-8            # (m/s)^2/s
    baro_bias: 1.0e-3                # m^2/s: the pressure field drifts ~2 m per hour
  r_max: [1.0e4, 1.0e4, 1.0e4, 1.0e4]  # m^2: ceilings of the adaptive R (north, east, up, baro)
  level_vertical_speed_var: 0.01     # m^2/s^2 in level flight (autopilot altitude hold: 0.1 m/s): the velocity's
                                     # vertical component tells level from climb / descent
  vertical_speed_max: 20.0           # m/s: climb / descent speeds, uniform within +-this
filter:
  alpha: 1.0
  beta: 2.0
  kappa: 0.0
  forgetting_factor: 0.99            # VB noise memory, ~100 measurements of each row
  prior_strength: 2.0                # weight (in measurements) of the model's noise values
  velocity_noise_window: 100         # velocity samples behind the adaptive input noise
  mode_epsilon: 1.0e-6               # modes with a smaller predicted probability are skipped
  resampling: optimal                # Fearnhead & Clifford selection of the mode histories
