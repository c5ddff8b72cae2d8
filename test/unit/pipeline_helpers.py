"""Shared by the pipeline's tests with a recording estimator (test_pipeline.py,
test_pipeline_samples.py): the stand-in estimator and its factory, and the samples they feed."""
import math

import numpy as np

from shepf_ros.core.types import Estimate
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.estimation.pipeline import EstimationPipeline
from shepf_ros.estimation.samples import (
    FixSample,
    VelocitySample,
)

LAT, LON, ALT = 29.3, 90.9, 7000.0


class Recorder:
    """Stands in for a core estimator: records every call, returns a finite estimate."""

    def __init__(self, model, reject_above=None, fail_at=None, x=None, **kwargs):
        self.kwargs = kwargs
        self.x = x  # fixed state to return (default: n = t)
        self.calls = []
        self.mode_names = model.mode_names
        self.reject_above = reject_above  # measurement altitudes above this are "gated"
        self.fail_at = fail_at

    def initialize_from_fix(self, t, y, u):
        self.calls.append(("init", t, y, np.array(u)))

    @property
    def source_noise(self):
        return ("noise of", id(self))  # a token: what the next estimator must adopt on a restart

    def adopt_source_noise(self, old):
        self.calls.append(("adopt", old))

    def step(self, t, u, y=None, gate=None, held_s=0.0, span_s=0.0):
        self.calls.append(("step", t, y, np.array(u), gate))
        if self.fail_at is not None and t >= self.fail_at:
            raise ValueError("boom")
        rejected = y is not None and self.reject_above is not None and y.h_m > self.reject_above
        m = len(self.mode_names)
        x = np.array([t, 0.0, 0.0, 0.0]) if self.x is None else np.array(self.x, dtype=float)
        return Estimate(t=t, x=x, P=np.eye(4), mode_probabilities=np.ones(m) / m,
                        map_mode=0, mode_names=self.mode_names,
                        diagnostics={"rejected": rejected, "refused": ("fix",) if rejected else ()})


def kinds_of(y):
    """The rows of a Measurement as the pipeline's kinds, for schedule checks."""
    if y is None:
        return None
    return "+".join(k for k, present in (("fix", y.has_fix), ("alt", not math.isnan(y.baro_m)),
                                          ("vel", y.velocity is not None)) if present)


def same_measurement(a, b) -> bool:
    if a is None or b is None:
        return a is b
    arrays = ("fix_var", "velocity", "acceleration")
    scalars = ("lat_deg", "lon_deg", "h_m", "baro_m", "baro_var")
    def eq(u, v):
        return np.array_equal(np.asarray(u, float), np.asarray(v, float), equal_nan=True)
    return (all(eq(getattr(a, k), getattr(b, k)) for k in scalars)
            and all((getattr(a, k) is None) == (getattr(b, k) is None)
                    and (getattr(a, k) is None or eq(getattr(a, k), getattr(b, k))) for k in arrays))


class Factory:
    def __init__(self, **options):
        self.options = options
        self.made = []

    def __call__(self, model, **kwargs):
        est = Recorder(model, **self.options, **kwargs)
        self.made.append(est)
        return est

    @property
    def calls(self):
        return [c for est in self.made for c in est.calls]


def make(model, factory=None, **params):
    p = EstimatorParams(**params)
    p.validate()
    factory = factory or Factory()
    return EstimationPipeline(p, model=model, estimator_factory=factory), factory


def fix(t, **kw):
    """A fix at ``t``; by default a little further north each time (a repeated position is stale)."""
    lat, lon, alt = kw.pop("lat", LAT + 1e-5 * t), kw.pop("lon", LON), kw.pop("alt", ALT)
    return FixSample(stamp=t, lat_deg=lat, lon_deg=lon, alt_m=alt, **kw)


def linear_velocity(t):
    """v(t) = (10 + t, 2 t, -1) m/s: linear, so interpolation is exact and the slope is (1, 2, 0)."""
    return np.array([10.0 + t, 2.0 * t, -1.0])


def velocities(t0, t1, dt):
    return [VelocitySample(t, linear_velocity(t)) for t in np.arange(t0, t1 + 1e-9, dt)]


def steps(factory):
    return [c for c in factory.calls if c[0] == "step"]

