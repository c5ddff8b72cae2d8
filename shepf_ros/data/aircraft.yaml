# General flight model: the default for a recording or a live feed without a procedure of its
# own. Six modes, the product of a lateral sub-mode {straight, turning} and a vertical one
# {level, climb, descent}. Transitions are driven by the estimated turn rate and vertical speed
# (guard features 4 and 5, see core/model_file.py) with the thresholds a flight-data analyst
# uses: turning above 1 deg/s of track rate, climbing or descending above 300 ft/min
# (1.524 m/s). Every mode can be reached and left. No datum: the first valid fix is the origin.
name: aircraft
projection: tangent_plane
dt_nominal: 0.1
# No velocity-bias states (decisions.md M6): a GNSS or ADS-B ground velocity has none, and one
# learnt where the fixes disagree with the velocity for other reasons carried the track off.
states: {turn_rate: true, velocity_bias: false, baro_bias: true}
track_measurement: true
modes:
  - {name: STRAIGHT_LEVEL, lateral: heading_hold, vertical: constant_height}
  - {name: STRAIGHT_CLIMB, lateral: heading_hold, vertical: climb}
  - {name: STRAIGHT_DESCENT, lateral: heading_hold, vertical: descent}
  - {name: TURN_LEVEL, lateral: turning, vertical: constant_height}
  - {name: TURN_CLIMB, lateral: turning, vertical: climb}
  - {name: TURN_DESCENT, lateral: turning, vertical: descent}
initial_mode: STRAIGHT_LEVEL
# Features: (n, e, down, psi [deg], turn_rate [deg/s], climb_rate [m/s]); a guard fires when
# L f - mu >= 0, with probability Phi(L f - mu; Sigma + L P L^T) per 0.1 s step.
lateral_transitions:
  - {from: heading_hold, to: turning, L: [[0, 0, 0, 0, 1, 0]], mu: [1.0], Sigma: [[0.09]]}     # left
  - {from: heading_hold, to: turning, L: [[0, 0, 0, 0, -1, 0]], mu: [1.0], Sigma: [[0.09]]}    # right
  - {from: turning, to: heading_hold, L: [[0, 0, 0, 0, 1, 0], [0, 0, 0, 0, -1, 0]], mu: [-1.0, -1.0],
     Sigma: [[0.09, 0.0], [0.0, 0.09]]}                                                          # |rate| < 1
vertical_transitions:
  - {from: constant_height, to: climb, L: [[0, 0, 0, 0, 0, 1]], mu: [1.524], Sigma: [[0.25]]}
  - {from: constant_height, to: descent, L: [[0, 0, 0, 0, 0, -1]], mu: [1.524], Sigma: [[0.25]]}
  - {from: climb, to: constant_height, L: [[0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, -1]], mu: [-1.524, -1.524],
     Sigma: [[0.25, 0.0], [0.0, 0.25]]}
  - {from: climb, to: descent, L: [[0, 0, 0, 0, 0, -1]], mu: [1.524], Sigma: [[0.25]]}
  - {from: descent, to: constant_height, L: [[0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, -1]], mu: [-1.524, -1.524],
     Sigma: [[0.25, 0.0], [0.0, 0.25]]}
  - {from: descent, to: climb, L: [[0, 0, 0, 0, 0, 1]], mu: [1.524], Sigma: [[0.25]]}
imm_rates:                           # 1/s, for the constant-rate IMM baseline: one change a minute
  STRAIGHT_LEVEL: {TURN_LEVEL: 0.01, STRAIGHT_CLIMB: 0.005, STRAIGHT_DESCENT: 0.005}
  STRAIGHT_CLIMB: {STRAIGHT_LEVEL: 0.01, TURN_CLIMB: 0.01}
  STRAIGHT_DESCENT: {STRAIGHT_LEVEL: 0.01, TURN_DESCENT: 0.01}
  TURN_LEVEL: {STRAIGHT_LEVEL: 0.02, TURN_CLIMB: 0.005, TURN_DESCENT: 0.005}
  TURN_CLIMB: {STRAIGHT_CLIMB: 0.02, TURN_LEVEL: 0.01}
  TURN_DESCENT: {STRAIGHT_DESCENT: 0.02, TURN_LEVEL: 0.01}
noise:
  P0: {position: [100.0, 100.0, 100.0], psi: 0.05, turn_rate: 3.0e-3,
       baro_bias: 1.0e4}             # baro bias: pressure and geometric height differ by ~100 m
  velocity_var: [0.25, 0.25, 0.25]   # m^2/s^2: a GNSS or ADS-B ground velocity, 0.5 m/s
  acceleration_var: 0.01             # m^2/s^4: an IMU, 0.1 m/s^2
  R0: [25.0, 25.0, 100.0]            # m^2 (north, east, up) for fixes reporting no covariance
  R0_baro: 100.0                     # m^2: 10 m barometric altitude noise (ADS-B: 25 ft steps)
  process:                           # model error beyond the inputs' noise, per second
    horizontal: 1.0e-2               # m^2/s (wind gusts, data timing)
    vertical: 1.0e-2                 # m^2/s
    level: 1.0e-1                    # m^2/s: altitude hold wanders by ~0.3 m/s^0.5
    heading_hold: 1.0e-5             # rad^2/s
    turning: 1.0e-4                  # rad^2/s
    turn_rate: 1.0e-5                # rad^2/s^3: roll in and out
    lateral_acceleration: 0.5        # m/s^2 of unpredictable lateral acceleration: at 100 m/s psi
                                     # wanders by 0.3 deg/s^0.5, and a hovering vehicle leaves on any track
    baro_bias: 1.0e-2                # m^2/s: the pressure field drifts ~6 m per hour
    timing: 0.07                     # s^2/s: a surveillance fix's age (its position is that old) is a
    timing_correlation: 1.0          # Gauss-Markov process of correlation time 1 s: its change between
                                     # fixes 1 s apart has variance 0.044 s^2, between fixes 10 s apart
                                     # 0.07 s^2 (at most 2 x its variance) (decisions.md M7); a floor:
                                     # the adaptive methods raise it to the change the fixes show
                                     # (a source whose positions are seconds old, M8)
    acceleration: 0.25               # m^2/s^3: the acceleration the velocity samples miss (0.5 m/s^2,
                                     # as lateral_acceleration): a velocity held 10 s after its last
                                     # sample puts the position 9 m (1 sigma) off
  r_max: [1.0e4, 1.0e4, 1.0e4, 1.0e4]
  reported_scale_min: 0.01           # a reported fix variance may be 100x pessimistic: ADS-B's NACp is
                                     # a 95 % bound, the OpenSky bags' 15 m a converter's guess
  # No level_vertical_speed_var: these vertical guards already act on the measured vertical speed,
  # so its evidence (core/vertical_speed.py) would count it twice (rega: MAP modes 82 -> 79 %).
filter:
  alpha: 1.0
  beta: 2.0
  kappa: 0.0
  forgetting_factor: 0.99
  prior_strength: 2.0
  velocity_noise_window: 100
  mode_epsilon: 1.0e-6
  resampling: optimal
