"""MAVLink -> estimator input samples, without rclpy.

``mapper`` (MAVLink messages -> samples, the field units and frames), ``clock`` (autopilot boot
time -> ROS time), ``link`` (heartbeat bookkeeping) and ``tlog`` (reading a ``.tlog``). The
``mavlink_bridge`` node wraps :class:`~shepf_ros.io.mavlink.mapper.MavlinkMapper` for live
links and ``shepf-replay`` reads telemetry logs with :func:`~shepf_ros.io.mavlink.tlog.read_tlog`
through the same mapper, so both use the same code.
"""
