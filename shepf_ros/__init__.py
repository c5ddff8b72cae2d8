"""shepf_ros: hybrid ASR-UPF estimation of an aircraft's position, track azimuth and flight mode.

``from shepf_ros import refine`` is the notebook entry point (:func:`refine`); importing the
package loads nothing else (no rclpy, no pandas, no filter).
"""


def refine(df, model="aircraft", smooth=False, **options):
    """Estimates of every flight of a traffic / OpenSky table ``df`` (a pandas DataFrame):
    :func:`shepf_ros.io.tables.api.refine`, imported on the first call."""
    from shepf_ros.io.tables.api import refine as refine_table

    return refine_table(df, model, smooth, **options)
