# Parameters of the shepf_ros estimator node (ROS 2 parameter-file format).
#   ros2 run shepf_ros estimator --ros-args --params-file config/estimator.yaml
# The values here are the built-in defaults (shepf_ros/estimation/params.py); units in brackets.
# MAVROS remapping:
#   -r fix:=/mavros/global_position/raw/fix -r velocity:=/mavros/global_position/raw/gps_vel
#   -r imu:=/mavros/imu/data
estimator:
  ros__parameters:
    # datum: [29.3, 90.9, 3567.5]  # [lat_deg, lon_deg, alt_m]; unset = model file's datum, else first fix
    model_file: ""                 # a file or a packaged name; empty = aircraft (the general flight model)
    method: asr_upf                # asr_upf | sr_ukf | asr_ukf | imm_ukf
    particles: 300                 # budget of mode histories (asr_upf)
    forgetting_factor: 0.0         # adaptive R forgetting factor, (0, 1]; 0 = the model file's
    resampling: ""                 # optimal | systematic | multinomial | stratified | residual; "" = the model file's
    seed: 0
    rate_hz: 10.0                  # [Hz] tick rate and time-update grid
    latency_s: 0.5                 # [s] samples wait this long for late, out-of-order arrivals
    fix_delay_s: 0.0               # [s] a fix measures the position this long before its stamp (PX4: EKF2_GPS_DELAY, 0.11)
    velocity_delay_s: 0.0          # [s] the same for the velocity (a receiver's velocity: as its fix; an EKF's: 0)
    input_timeout_s: 30.0          # [s] velocity older than this restarts the filter (shorter gaps are predicted through)
    track_loss_fixes: 5            # consecutive gated fixes that mean a lost track (restart); 0 = never
    track_loss_s: 4.0              # gated fixes in a row spanning this long [s] also mean a lost track; 0 = never
    max_datum_distance_km: 500.0   # [km] a model's datum further from the first fix is an error
    future_tolerance_s: 1.0        # [s] stamps further ahead of the clock are rejected
    max_measurement_rate_hz: 25.0  # [Hz] faster fixes / altitudes are dropped
    buffer_limit: 10000            # buffered samples
    frame_id: map_ned              # NED frame at the datum (REP 103/105)
    child_frame_id: base_link      # odometry child frame: x along the track, z down
    velocity_frame: enu            # enu (REP 103, MAVROS) | ned
    imu_frame: enu                 # enu (ENU world, FLU body) | ned (NED world, FRD body)
    use_imu: true                  # false = acceleration from velocity differences
    altitude_source: altitude      # altitude (PointStamped z, MSL) | pressure (FluidPressure) | none
    qnh_pa: 101325.0               # [Pa] QNH for the ISA pressure altitude
    rejection_probability: 0.001   # outlier gate: innovations less likely than this are not fused; 0 = off
    velocity_sigma_mps: 0.5        # [m/s] reported in odometry twist covariance
    qos_depth: 20                  # best-effort sensor subscription depth
    diagnostics_period_s: 1.0      # [s]
    reset_keeps_datum: true        # ~/reset keeps the datum in use
    smoothing_lag_s: 0.0           # [s] > 0: also smoothed_pose, lagging this much (fixed-lag smoother); 0 = off
