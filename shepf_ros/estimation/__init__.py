"""The application layer between the numerical core and the adapters (io, ros, sim).

``samples`` (time-stamped inputs), ``settings`` (the schema of a setting), ``params`` (every
estimator setting) and ``pipeline`` (the time-ordered buffer and tick scheduler that drives the
core's estimator). No rclpy, no
message or file formats: those are the adapters' business.
"""
