"""The trajectory-table column convention (``traffic`` / OpenSky state vectors) and its units.

Columns of an input table (one row per aircraft state, many aircraft interleaved):

==================  ========================================================================
``timestamp``       time of the state: a UTC datetime (naive = UTC), or epoch seconds
``icao24``          the aircraft's 24-bit ICAO address (hex string); one aircraft per value
``latitude``        WGS-84 latitude [deg]
``longitude``       WGS-84 longitude [deg]
``altitude``        barometric (pressure) altitude [ft], referenced to 1013.25 hPa
``geoaltitude``     geometric (GNSS) altitude [ft]
``groundspeed``     ground speed [kt]
``track``           track angle [deg], clockwise from true north
``vertical_rate``   vertical rate [ft/min], positive up
==================  ========================================================================

Required: ``timestamp``, ``icao24``, ``latitude``, ``longitude`` and one of ``altitude`` /
``geoaltitude``. Optional: ``callsign``, ``nacp`` (or ``NACp``: navigation accuracy category
for position, sets the fix covariance), ``onground`` (true rows are dropped), ``last_position``
(OpenSky: epoch [s, or ms if > 1e11] or datetime when the position was received; the fix is
stamped there, and a row repeating the previous row's ``last_position`` brings no new fix),
and the velocity columns (``groundspeed``, ``track``, ``vertical_rate``: all three, else the
velocity is derived from the fixes). ``--columns new=old,...`` renames a table's own columns
to these names (``timestamp=time,icao24=hex``).

OpenSky's state-vector datasets (opensky-network.org/datasets/states, the historical database's
``state_vectors_data4``) name and scale their columns otherwise: ``time`` [epoch s], ``lat``,
``lon``, ``baroaltitude`` / ``geoaltitude`` [m], ``velocity`` [m/s], ``heading`` (the track
[deg]), ``vertrate`` [m/s], ``lastposupdate`` [epoch s]. A table with ``time``, ``lat`` and
``lon`` and none of ``timestamp`` / ``latitude`` / ``longitude`` is read as one
(:data:`OPENSKY_STATES`): renamed and converted to the units above, so that a rename alone
cannot read its metres as feet.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

FT_M = 0.3048  # [m / ft]
KT_MPS = 1852.0 / 3600.0  # [m/s per kt]
FT_PER_MIN_MPS = FT_M / 60.0  # [m/s per ft/min]
NM_M = 1852.0  # [m / NM]
MS_EPOCH_ABOVE = 1e11  # an epoch value above this is milliseconds (1e11 s is the year 5138)

REQUIRED = ("timestamp", "icao24", "latitude", "longitude")
ALTITUDES = ("altitude", "geoaltitude")  # at least one of them is required
VELOCITY = ("groundspeed", "track", "vertical_rate")  # all three or no velocity samples
OPTIONAL = ("callsign", "nacp", "onground", "last_position")
KNOWN = REQUIRED + ALTITUDES + VELOCITY + OPTIONAL
# OpenSky's state-vector datasets: their column -> (ours, factor from their unit to ours)
OPENSKY_STATES = {"time": ("timestamp", None), "lat": ("latitude", None), "lon": ("longitude", None),
                  "baroaltitude": ("altitude", 1.0 / FT_M), "geoaltitude": ("geoaltitude", 1.0 / FT_M),
                  "velocity": ("groundspeed", 1.0 / KT_MPS), "heading": ("track", None),
                  "vertrate": ("vertical_rate", 1.0 / FT_PER_MIN_MPS),
                  "lastposupdate": ("last_position", None)}

# NACp -> EPU: the 95 % horizontal position bound [m] (RTCA DO-260B / DO-242A); 0 = unknown.
NACP_EPU_M = {11: 3.0, 10: 10.0, 9: 30.0, 8: 0.05 * NM_M, 7: 0.1 * NM_M, 6: 0.3 * NM_M,
              5: 0.5 * NM_M, 4: 1.0 * NM_M, 3: 2.0 * NM_M, 2: 4.0 * NM_M, 1: 10.0 * NM_M}
# The radius holding 95 % of a circular 2-D Gaussian, in units of its per-axis sigma:
# P(r < R) = 1 - exp(-R^2 / (2 sigma^2)) = 0.95  =>  R = sigma sqrt(-2 ln 0.05) (2.4477).
CHI2_2D_95_RADIUS = math.sqrt(-2.0 * math.log(0.05))
# Without a NACp: the generic ADS-B fix noise of the shared OpenSky bags, 1 sigma [m].
DEFAULT_SIGMA_H_M = 15.0
DEFAULT_SIGMA_V_M = 25.0


class TableError(ValueError):
    """A table that cannot be read as trajectories; the message is one line for the user."""


def parse_column_map(text: str | None) -> dict[str, str]:
    """``"timestamp=time,icao24=hex"`` -> ``{"time": "timestamp", "hex": "icao24"}`` (the table's
    name -> the convention's name, a ``DataFrame.rename`` mapping)."""
    renames: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in (text or "").split(","))):
        new, sep, old = (s.strip() for s in item.partition("="))
        if not sep or not new or not old:
            raise TableError(f"--columns entry {item!r} is not new=old")
        if new not in KNOWN:
            raise TableError(f"--columns: unknown column {new!r} (known: {', '.join(KNOWN)})")
        renames[old] = new
    return renames


def normalise(table: pd.DataFrame, renames: dict[str, str] | None = None) -> pd.DataFrame:
    """The table in the convention: renamed, checked, ``t_s`` (epoch seconds of ``timestamp``,
    float) and ``fix_t_s`` (epoch seconds of ``last_position``, NaN without it) added, numbers
    as float, ``icao24`` lower-case strings. Raises :class:`TableError` naming a missing column
    or one that cannot be read."""
    df = table.rename(columns=renames or {})
    if is_opensky_states(df):
        df = from_opensky_states(df)
    if "NACp" in df.columns and "nacp" not in df.columns:
        df = df.rename(columns={"NACp": "nacp"})
    for name in REQUIRED:
        if name not in df.columns:
            raise TableError(f"missing required column {name!r} (columns: {', '.join(map(str, df.columns))}; "
                             f"rename with --columns {name}=YOURS)")
    if not any(a in df.columns for a in ALTITUDES):
        raise TableError("missing required column 'altitude' or 'geoaltitude' (an altitude in ft)")
    out = pd.DataFrame(index=pd.RangeIndex(len(df)))
    out["t_s"] = epoch_seconds(df["timestamp"], "timestamp")
    out["fix_t_s"] = epoch_seconds(df["last_position"], "last_position") \
        if "last_position" in df.columns else np.nan
    out["icao24"] = _addresses(df["icao24"])
    out["callsign"] = df["callsign"].astype("string").str.strip().fillna("").to_numpy() \
        if "callsign" in df.columns else ""
    for name in ("latitude", "longitude", *ALTITUDES, *VELOCITY, "nacp"):
        out[name] = _numbers(df[name], name) if name in df.columns else np.nan
    out["onground"] = _booleans(df["onground"]) if "onground" in df.columns else False
    return out


def is_opensky_states(df: pd.DataFrame) -> bool:
    """Whether ``df``'s columns are those of an OpenSky state-vector dataset (module docstring)."""
    names = set(df.columns)
    return {"time", "lat", "lon"} <= names and not {"timestamp", "latitude", "longitude"} & names


def from_opensky_states(df: pd.DataFrame) -> pd.DataFrame:
    """An OpenSky state-vector table renamed and scaled to the convention (:data:`OPENSKY_STATES`)."""
    out = df.drop(columns=[c for c in OPENSKY_STATES if c in df.columns])
    for theirs, (ours, factor) in OPENSKY_STATES.items():
        if theirs in df.columns:
            out[ours] = df[theirs] if factor is None else _numbers(df[theirs], theirs) * factor
    return out


def epoch_seconds(column: pd.Series, name: str) -> np.ndarray:
    """A datetime (naive = UTC) or epoch [s, or ms above 1e11] column -> epoch seconds (N,) float."""
    if pd.api.types.is_datetime64_any_dtype(column.dtype):
        return _datetime_seconds(column)
    if pd.api.types.is_numeric_dtype(column.dtype) and not pd.api.types.is_bool_dtype(column.dtype):
        t = column.to_numpy(dtype=float, na_value=np.nan)
        return np.where(np.abs(t) > MS_EPOCH_ABOVE, t / 1e3, t)
    try:
        return _datetime_seconds(pd.to_datetime(column, utc=True, format="mixed"))
    except (TypeError, ValueError):
        raise TableError(f"column {name!r} holds neither datetimes nor epoch seconds "
                         f"(first value {column.iloc[0]!r})") from None


def _datetime_seconds(column: pd.Series) -> np.ndarray:
    ts = column.dt.tz_localize("UTC") if column.dt.tz is None else column.dt.tz_convert("UTC")
    ns = ts.dt.as_unit("ns").to_numpy(dtype="datetime64[ns]").astype(np.int64)  # NaT: int64 min
    return np.where(ts.isna().to_numpy(), np.nan, ns / 1e9)


def _addresses(column: pd.Series) -> np.ndarray:
    """``icao24`` (N,) as lower-case strings; an empty one, or one that cannot name a folder of
    the output (``/``, ``\\``, a leading ``.``), is an error naming its row."""
    text = column.astype("string").str.strip().str.lower()
    bad = text.isna() | (text == "") | text.str.contains(r"[/\\]", regex=True) | text.str.startswith(".")
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy(dtype=bool, na_value=True))[0])
        raise TableError(f"column 'icao24' has no usable aircraft address in row {i} ({column.iloc[i]!r})")
    return text.to_numpy(dtype=object)


def _numbers(column: pd.Series, name: str) -> np.ndarray:
    values = pd.to_numeric(column, errors="coerce")
    bad = values.isna() & column.notna()
    if bad.any():
        raise TableError(f"column {name!r} is not numeric (row {int(np.flatnonzero(bad)[0])}: "
                         f"{column[bad].iloc[0]!r})")
    return values.to_numpy(dtype=float, na_value=np.nan)


def _booleans(column: pd.Series) -> np.ndarray:
    if pd.api.types.is_bool_dtype(column.dtype) or pd.api.types.is_numeric_dtype(column.dtype):
        return column.fillna(False).astype(bool).to_numpy()
    return column.astype("string").str.strip().str.lower().isin(["true", "1", "t", "yes"]).to_numpy()


def nacp_sigma_m(nacp: float) -> float:
    """Per-axis horizontal 1-sigma [m] of a NACp (the EPU is the 2-D 95 % radius), NaN for an
    unknown or missing category (0, NaN, out of range)."""
    if not math.isfinite(nacp):
        return math.nan
    epu = NACP_EPU_M.get(int(nacp))
    return math.nan if epu is None else epu / CHI2_2D_95_RADIUS
