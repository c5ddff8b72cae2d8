"""``shepf_ros.refine``: the table replay for notebooks, on a DataFrame in memory.

>>> from shepf_ros import refine
>>> estimates = refine(flights_df)             # traffic / OpenSky columns, one or many flights
>>> estimates.attrs["summary"]                 # one row per flight (status, counts, modes)
"""
from __future__ import annotations

from dataclasses import replace

import pandas as pd

from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.io.tables.columns import normalise
from shepf_ros.io.tables.flights import DEFAULT_GAP_S, split_flights
from shepf_ros.io.tables.output import summary_table
from shepf_ros.io.tables.run import estimate_flight, table_defaults


def refine(df: pd.DataFrame, model="aircraft", smooth: bool = False, *, columns: dict | None = None,
           flight_gap_s: float = DEFAULT_GAP_S, params: EstimatorParams | None = None) -> pd.DataFrame:
    """Estimate every flight of ``df`` (the traffic / OpenSky columns of
    :mod:`shepf_ros.io.tables.columns`; ``columns``: a ``{table_name: convention_name}`` rename)
    and return the estimates table of :mod:`shepf_ros.io.tables.output`, the flights one after
    the other (``flight_id`` tells them apart), with the per-flight summary as
    ``result.attrs["summary"]``.

    ``model``: a packaged model name, a model file, or a ``HybridModel``; ``smooth``: the
    smoothed estimates instead of the filtered ones (the replay's smoother, ``--smooth``);
    ``flight_gap_s`` [s]: a new flight after this long without a row; ``params``: the
    estimator's parameters (default: the packaged ``config/estimator.yaml`` values on the
    tables' 1 Hz grid, :func:`~shepf_ros.io.tables.run.table_defaults`).
    Raises ``ValueError`` (``TableError``, ``ModelFileError``) for a bad table or model."""
    from shepf_ros.core.model_file import load_model

    params = params if params is not None else table_defaults(EstimatorParams())
    hybrid = load_model(model) if isinstance(model, str) else model
    if isinstance(model, str):
        params = replace(params, model_file=model)
    frames, summary = [], []
    for flight in split_flights(normalise(df, columns), flight_gap_s):
        result = estimate_flight(flight, params, hybrid, smooth)
        frames.append(result.frame)
        summary.append(result.summary)
    out = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    out.attrs["summary"] = summary_table(summary)
    return out
