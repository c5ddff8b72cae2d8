"""shepf_ros: hybrid ASR-UPF estimation of an aircraft's position, track azimuth and flight mode.

``from shepf_ros import refine`` is the notebook entry point (:func:`refine`); importing the
package loads nothing else (no rclpy, no pandas, no filter).
"""
import importlib


def refine(df, model="aircraft", smooth=False, **options):
    """Estimates of every flight of a traffic / OpenSky table ``df`` (a pandas DataFrame):
    :func:`shepf_ros.io.tables.api.refine`, imported on the first call (by name, so that a
    type check of one layer, ``mypy shepf_ros/core``, does not pull in every other)."""
    api = importlib.import_module("shepf_ros.io.tables.api")
    return api.refine(df, model, smooth, **options)
