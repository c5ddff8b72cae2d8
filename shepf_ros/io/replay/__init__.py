"""``shepf-replay`` (also ``ros2 run shepf_ros replay``): run the estimator over a recording.

``shepf-replay [INPUT] [--out DIR] [--params estimator.yaml] [--model FILE] [--topic-map ...]``

INPUT is a rosbag2 (directory, ``.db3`` or ``.mcap``), a ROS 1 ``.bag`` or a MAVLink ``.tlog``;
without INPUT the embedded simulated recording (``shepf_ros/data/demo_flight``) is replayed.
No rclpy: messages are read with ``rosbags`` (or pymavlink for ``.tlog``), turned into samples
by :mod:`shepf_ros.io.convert` (or :mod:`shepf_ros.io.mavlink.mapper`) and fed to the same
:class:`~shepf_ros.estimation.pipeline.EstimationPipeline` as the estimator node, with the node's
parameter file, and driven by the pipeline's own offline loop
(:meth:`EstimationPipeline.iter_run`, in record order): the replay clock is the newest header
stamp seen, so the result does not depend on record times or wall time.

Topics: each input role (fix, altitude, pressure, velocity, imu) is looked up by
``--topic-map`` (``role=/topic,...``), else by the node's default name (``/fix``, ...), else as
the only topic of the role's message type. A fix topic is required. Without a velocity topic,
or while it is silent, the pipeline derives the ground velocity from the fixes
(:class:`~shepf_ros.estimation.fix_velocity.FixVelocity`, counted in the summary).

Outputs in DIR: ``bag/`` (rosbag2: the recording's topics copied as Jazzy CDR, plus
``/shepf/pose`` PoseWithCovarianceStamped, ``/shepf/mode_probabilities`` Float64MultiArray,
``/shepf/mode`` String, ``/shepf/odometry`` Odometry), ``estimates.csv``, ``track.png``,
``summary.json``; a summary is printed. Ctrl-C stops early and leaves all of them, closed and
valid, for the part that was processed (exit 130). Errors are one line on stderr, exit 2.

Modules: ``sources`` (rosbag2 / ROS 1 bag / ``.tlog`` -> events and samples), ``run`` (the job),
``outputs`` (output bag messages, ``estimates.csv``, ``track.png``, the summary and the
comparison with the truth), ``cli`` (arguments and ``main``).
"""
