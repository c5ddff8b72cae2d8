"""MAVLink -> estimator input samples, without rclpy.

``mapper`` (MAVLink messages -> samples: the field units and frames, the altitude and velocity
choices), ``clock`` (one time base: autopilot boot time, epoch stamps and unstamped messages
-> ROS time), ``topics`` (samples <-> the bridge's ROS messages), ``link`` (heartbeat
bookkeeping) and ``tlog`` (reading a ``.tlog``). The ``mavlink_bridge`` node wraps
:class:`~shepf_ros.io.mavlink.mapper.MavlinkMapper` for live links and ``shepf-replay`` reads
telemetry logs with :func:`~shepf_ros.io.mavlink.tlog.read_tlog` through the same mapper,
settings (:class:`~shepf_ros.estimation.params.BridgeParams`) and messages, so both use the
same code.
"""
