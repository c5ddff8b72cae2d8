"""What the filter starts from besides the first fix: the configured model file, and the check
that a model file's datum is for the place of that fix.

Units: latitudes and longitudes [deg], distances [km].
"""
from __future__ import annotations

from ..core.geodesy import Datum, great_circle_distance_m
from .params import EstimatorParams

DEFAULT_MODEL = "aircraft"  # the general flight model, for any recording or live feed without a procedure


def load_configured_model(params: EstimatorParams, default: str = DEFAULT_MODEL):
    """The model file of ``params.model_file``, or the packaged ``default`` when it is empty.
    Raises ``core.model_file.ModelFileError`` (a ValueError) naming the file and field."""
    from ..core.model_file import load_model

    return load_model(params.model_file or default)


def datum_distance_km(datum: Datum, lat_deg: float, lon_deg: float) -> float:
    """Great-circle distance [km] from the datum to (lat, lon) (``geodesy.great_circle_distance_m``)."""
    return great_circle_distance_m(datum.lat_deg, datum.lon_deg, lat_deg, lon_deg) / 1e3


def far_datum_problem(datum: Datum, lat_deg: float, lon_deg: float, max_km: float) -> str | None:
    """Why a model file's ``datum`` cannot anchor a first fix at (``lat_deg``, ``lon_deg``): it is
    more than ``max_km`` [km] away, so the model is for another place. None when it is not."""
    far = datum_distance_km(datum, lat_deg, lon_deg)
    if far > max_km:
        return (f"the model file's datum ({datum.lat_deg:.4f}, {datum.lon_deg:.4f}) is {far:.0f} km "
                "from the first fix: that model is for another place; give a datum, or a "
                "model without one")
    return None
