generator: shepf-sim
seed: 0
scale: 1.0
duration_s: null
start_time_s: 1700000000.0
datum:
  lat_deg: 29.3
  lon_deg: 90.9
  h_m: 3567.5
mode_names:
- HH_CH
- TN_CH
- HH_DT
- TN_DT
switch_times_s:
- 396.1
- 560.8000000000001
- 633.9000000000001
config:
  dt: 0.1
  datum_lat_deg: 29.3
  datum_lon_deg: 90.9
  aerodrome_elevation_m: 3567.5
  magnetic_variation_deg: -0.3
  iaf_altitude_m: 7200.0
  outbound_track_mag_deg: 107.0
  inbound_track_mag_deg: 274.0
  switch_stats:
    wpt1_height:
    - 2241.767
    - 3.046
    wpt1_azimuth:
    - 108.127
    - 1.862
    wpt2_height:
    - 2086.072
    - 2.536
    wpt2_azimuth:
    - 274.845
    - 1.387
    level_height:
    - 1786.758
    - 1.653
  randomize_switches: true
  outbound_speed_mps: 115.0
  inbound_speed_mps: 100.0
  outbound_descent_rate_mps: 3.5
  final_descent_rate_mps: 4.4
  turn_rate_deg_s: 1.2
  bank_limit_deg: 25.0
  turn_direction: left
  roll_time_s: 5.0
  pitch_time_s: 8.0
  capture_time_s: 10.0
  level_duration_s: 72.0
  earth: curved
  wind_ne_mps:
  - 0.0
  - 0.0
  fix_rate_hz: 1.0
  baro_rate_hz: 5.0
  velocity_rate_hz: 10.0
  imu_rate_hz: 10.0
  stamp_jitter_s: 0.0
  fix_sigma_h_m: 3.0
  fix_sigma_v_m: 5.0
  baro_sigma_m: 2.0
  baro_bias_m: 0.0
  velocity_sigma_mps: 0.1
  velocity_bias_sigma_mps: 0.05
  imu_sigma_mps2: 0.05
  imu_bias_sigma_mps2: 0.01
  duration_scale: 1.0
