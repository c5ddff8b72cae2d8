"""Shared helpers of the new core's tests: the scratch driver's tick generator and cached flights.

The step from t_prev to t uses the inputs at t_prev (the driver's convention): ``ticks`` yields
``(stamp, u, y)`` with ``u`` the latest velocity / IMU samples *at or before* ``stamp``; the
caller steps with the ``u`` of the previous tick.
"""
from __future__ import annotations

import functools
from itertools import groupby

import numpy as np
import pytest

from shepf_ros.core.types import Measurement

try:  # the sample types may move from io to estimation
    from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample
except ImportError:  # pragma: no cover - the current location
    from shepf_ros.io.samples import AltitudeSample, FixSample, ImuSample, VelocitySample


def ticks(flight):
    """(stamp, u (6,) or None, y Measurement or None) per distinct stamp of a simulated flight."""
    v = a = None
    for stamp, group in groupby(flight.samples(), key=lambda s: s.stamp):
        y = None
        vel = acc = None
        for s in group:
            if isinstance(s, VelocitySample):
                v = vel = np.asarray(s.v_ned, float)
            elif isinstance(s, ImuSample):
                a = acc = np.asarray(s.a_ned, float)
            elif isinstance(s, FixSample):
                m = Measurement.fix(s.lat_deg, s.lon_deg, s.alt_m)
                y = m if y is None else m.merge(y)
            elif isinstance(s, AltitudeSample):
                m = Measurement.height(s.alt_m)
                y = m if y is None else y.merge(m)
        extra = ([Measurement.track(vel)] if vel is not None else []) + \
                ([Measurement.imu(acc)] if acc is not None else [])
        for m in extra:
            y = m if y is None else y.merge(m)
        u = None if v is None or a is None else np.concatenate([v, a])
        yield stamp, u, y


def run_estimator(est, flight, t_end=None, on_step=None):
    """Drive ``est`` over ``flight`` as the scratch driver does: initialise from the first fix
    with a height (and inputs), then step from t_prev to t with the inputs of t_prev.
    ``on_step(t, estimate, y)`` is called after every step. Returns the list of estimates."""
    out = []
    u_prev = None
    for t, u, y in ticks(flight):
        if t_end is not None and t > t_end:
            break
        if not est.initialized:
            if u is not None and y is not None and y.has_fix and np.isfinite(y.h_m):
                est.initialize_from_fix(t, y, u)
                u_prev = u
            continue
        e = est.step(t, u_prev, y)
        out.append(e)
        if on_step is not None:
            on_step(t, e, y)
        if u is not None:
            u_prev = u
    return out


@functools.lru_cache(maxsize=8)
def flight(scale: float = 0.5, seed: int = 0, **changes):
    """A simulated base-turn flight (cached: tests must not modify it)."""
    from dataclasses import replace

    from shepf_ros.sim.simulator import SimConfig, simulate_flight

    cfg = SimConfig().scaled(scale)
    if changes:
        cfg = replace(cfg, **changes)
    return simulate_flight(cfg, seed)


@pytest.fixture(scope="session")
def short_flight():
    return flight(0.5, 0)
