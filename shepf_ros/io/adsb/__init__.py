"""Live ADS-B: Mode S frames from a 1090 MHz receiver -> one refined track per aircraft.

``frames.py`` (the frame record), ``beast.py`` / ``avr.py`` (the receivers' wire formats),
``clock.py`` (the 12 MHz counter -> UTC), ``sources.py`` / ``tcp.py`` / ``files.py`` (where
frames come from), ``decode.py`` (rs1090), ``accuracy.py`` (NACp -> covariance),
``positions.py`` (CPR resolution per aircraft, implausible jumps), ``receiver.py`` (frames ->
samples per aircraft), ``tracker.py`` (one ``EstimationPipeline`` per aircraft), ``params.py``
(the settings), ``table.py`` (the refined tracks as Parquet), ``cli.py`` (``shepf-adsb``).
No rclpy here; the node is ``shepf_ros/ros/adsb_tracker_node.py``.
"""
