"""The application layer between the numerical core and the adapters (io, ros, sim).

``samples`` (time-stamped inputs), ``settings`` (the schema of a setting), ``params`` (every
estimator setting) and ``pipeline`` (the tick scheduler that drives the core's estimator) with
its parts: ``buffer`` (the time-ordered sample buffer and the step inputs), ``track`` (the
lost-track rule), ``start`` (the configured model, the far-datum check), ``measurements``,
``series`` and ``fix_velocity``. No rclpy, no message or file formats: those are the adapters'
business.
"""
