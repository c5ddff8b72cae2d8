# Parameters of the ADS-B tracker (ros2 run shepf_ros adsb_tracker; shepf-adsb --params-file).
# Exactly the defaults of shepf_ros/io/adsb/params.py (a test checks); descriptions:
# ros2 param describe /adsb_tracker <name>, or shepf-adsb --help.
adsb_tracker:
  ros__parameters:
    source: localhost:30005
    rate: 1.0
    receiver: []
    silence_s: 60.0
    pair_window_s: 10.0
    local_window_s: 30.0
    max_speed_mps: 400.0
    position_slack_m: 500.0
    max_range_km: 600.0
    use_altitude_replies: true
    clock_resync_s: 10.0
    reconnect_max_s: 10.0
    model_file: aircraft
    position_timing: 0.001
    method: asr_upf
    particles: 100
    seed: 0
    rate_hz: 1.0
    latency_s: 0.5
    input_timeout_s: 30.0
    rejection_probability: 0.001
    track_loss_fixes: 3
    track_loss_s: 10.0
    frame_id: map_ned
    publish_period_s: 0.1
    tracks_period_s: 1.0
