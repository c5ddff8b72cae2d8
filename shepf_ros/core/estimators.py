"""The estimators behind one interface: hybrid ASR-UPF, hybrid SR-UKF (the paper's baseline),
adaptive hybrid SR-UKF (adaptation without particles) and IMM-UKF (constant transitions).

    est = make_estimator(load_model(), "asr_upf", particles=300, seed=0)
    est.initialize_from_fix(t0, Measurement.fix(lat, lon, h), u0)
    estimate = est.step(t, u, y)      # y: Measurement or None

Time ``t`` [s] is any monotonic clock (ROS time, sim time); steps take ``dt = t - t_prev``.
Inputs ``u`` (6,) are in the aircraft's local NED axes; they are rotated into the datum's axes
(meridian convergence, exact) at the current position estimate before use.
The same seed gives bit-identical output.
"""
from __future__ import annotations

import numpy as np

from .geodesy import Datum, geodetic_to_ned, great_circle_geodetic_to_ned, rotate_local_ned_to_datum
from .hybrid import FilterConfig, HybridFilter
from .measurement import MeasurementModel
from .model_file import IMPORTANCE_PRIORS, RESAMPLING, HybridModel
from .types import INPUT_DIM, STATE_DIM, Estimate, Measurement

METHODS = ("asr_upf", "sr_ukf", "asr_ukf", "imm_ukf")
NORTH_STEP_DEG = 1e-5  # ~1 m: the step that finds local north's direction on the great-circle map


class HybridEstimator:
    """A hybrid estimator over the modes of ``model`` (see ``make_estimator``)."""

    def __init__(self, model: HybridModel, method: str, config: FilterConfig, rng: np.random.Generator,
                 datum: Datum, Q0=None, R0=None):
        self.model = model
        self.method = method
        self.datum = datum
        self.mode_names = model.mode_names
        self.meas = MeasurementModel(datum, model.projection)
        self._filter = HybridFilter(model, self.meas, config, rng, Q0=Q0, R0=R0)
        self.t: float | None = None
        self.last: Estimate | None = None

    @property
    def initialized(self) -> bool:
        return self.t is not None

    @property
    def downdate_fallbacks(self) -> int:
        return self._filter.n_fallback

    def initialize(self, t: float, x0, P0=None) -> None:
        """Start at time t [s] from x0 (4,) (n, e, d [m], psi [rad]) and P0 (4, 4) (default: model P0)."""
        t = _finite_scalar(t, "t")
        x0 = _finite_array(x0, (STATE_DIM,), "x0").copy()
        x0[3] = np.mod(x0[3], 2.0 * np.pi)
        P0 = np.diag(self.model.P0) if P0 is None else _finite_array(P0, (STATE_DIM, STATE_DIM), "P0")
        if not np.allclose(P0, P0.T) or np.linalg.eigvalsh(P0).min() <= 0:
            raise ValueError("P0 must be symmetric positive definite")
        self._filter.initialize(x0, P0)
        self.t = t
        self.last = None

    def initialize_from_fix(self, t: float, y: Measurement, u) -> None:
        """Start from a full fix (position) and the inputs' velocity (azimuth = its track)."""
        _check_measurement(y)
        if not y.present.all():
            raise ValueError("initialize_from_fix needs a full fix (lat, lon and h)")
        u = _finite_array(u, (INPUT_DIM,), "u")
        to_ned = geodetic_to_ned if self.model.projection == "tangent_plane" else great_circle_geodetic_to_ned
        n, e, d = to_ned(*y.values, self.datum)
        v = rotate_local_ned_to_datum(u[:3], y.values[0], y.values[1], self.datum)
        self.initialize(t, np.array([n, e, d, np.arctan2(v[1], v[0])], float))

    def step(self, t: float, u, y: Measurement | None = None, gate: float | None = None) -> Estimate:
        """Advance to time t [s] with inputs u (6,) and an optional (partial) measurement.

        ``gate``: chi-square threshold on the measurement's NIS; above it the measurement is
        not fused (``diagnostics["rejected"]``). Raises ``ValueError`` on bad input (NaN/inf,
        wrong shape, time going backwards, not initialised); the state is left untouched then.
        """
        if not self.initialized:
            raise ValueError("estimator not initialised: call initialize() or initialize_from_fix() first")
        t = _finite_scalar(t, "t")
        dt = t - self.t
        if dt < 0:
            raise ValueError(f"time went backwards: t={t} < previous t={self.t} (dt={dt:.6g} s)")
        u = _finite_array(u, (INPUT_DIM,), "u")
        if y is not None:
            _check_measurement(y)
        if gate is not None and not gate > 0:
            raise ValueError(f"gate must be > 0, got {gate}")
        u_datum = self._to_datum_axes(u)
        r = self._filter.step(u_datum, dt, y, gate)
        if not (np.isfinite(r.x).all() and np.isfinite(r.P).all()):
            raise FloatingPointError("estimator produced a non-finite state; this is a bug, please report it")
        self.t = t
        self.last = Estimate(
            t=t, x=r.x, P=r.P, mode_probabilities=r.alpha, map_mode=int(np.argmax(r.alpha)),
            mode_names=self.mode_names, innovation_nis=r.nis,
            diagnostics={"n_eff": r.n_eff, "downdate_fallbacks": self._filter.n_fallback,
                         "resampled": r.resampled, "rejected": r.rejected},
        )
        return self.last

    def _to_datum_axes(self, u: np.ndarray) -> np.ndarray:
        """Inputs (6,) from the aircraft's local NED axes to the axes of the model's frame.

        Tangent plane: the exact 3-D rotation into the datum's NED axes (its d is along the
        datum's down). Great circle: d is h0 - h, so the local vertical stays the vertical and
        only the horizontal components turn, by the angle from local north to the map's north
        at the aircraft (taken from the map itself). The full 3-D rotation there tilted the
        velocity by the distance's angle at the earth's centre: ~0.8 m/s of false vertical speed
        45 km out (found by the benchmark: matched SR-UKF height RMSE 12.7 m, 0.35 m without).
        """
        x = self.last.x if self.last is not None else self._filter.xq[self._filter.model.initial_mode]
        lat, lon, h = self.meas.geodetic(x)
        out = np.empty(INPUT_DIM)
        if self.model.projection == "tangent_plane":
            out[:3] = rotate_local_ned_to_datum(u[:3], lat, lon, self.datum)
            out[3:] = rotate_local_ned_to_datum(u[3:], lat, lon, self.datum)
            return out
        n0, e0, _ = great_circle_geodetic_to_ned(lat, lon, h, self.datum)
        n1, e1, _ = great_circle_geodetic_to_ned(lat + NORTH_STEP_DEG, lon, h, self.datum)
        g = np.arctan2(e1 - e0, n1 - n0)  # map azimuth of local north [rad]
        c, s = np.cos(g), np.sin(g)
        for i in (0, 3):  # velocity, acceleration: (n, e) rotated, down kept
            out[i], out[i + 1], out[i + 2] = c * u[i] - s * u[i + 1], s * u[i] + c * u[i + 1], u[i + 2]
        return out


def make_estimator(model: HybridModel, method: str = "asr_upf", particles: int = 300,
                   seed: int | np.random.Generator | None = 0, datum: Datum | None = None,
                   forgetting_factor: float | None = None, resample_threshold: float | None = None,
                   resampling: str | None = None, Q0=None, R0=None,
                   importance_prior: str | None = None) -> HybridEstimator:
    """Build an estimator.

    method: one of ``METHODS``; particles: N for ``asr_upf`` (ignored by the others);
    seed: int or ``numpy.random.Generator``; datum: overrides the model file's datum;
    Q0 (4,) / R0 (3,) or (4,) variances override the model's (e.g. the "matched" regime);
    forgetting_factor, resample_threshold, resampling, importance_prior override the model
    file's filter section.
    """
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not one of {METHODS}")
    datum = datum if datum is not None else model.datum
    if datum is None:
        raise ValueError("no datum: the model file has none, pass datum=Datum(lat, lon, h)")
    b = model.forgetting_factor if forgetting_factor is None else float(forgetting_factor)
    if not 0 < b < 1:
        raise ValueError(f"forgetting_factor must be in (0, 1), got {b}")
    thr = model.resample_threshold if resample_threshold is None else float(resample_threshold)
    if not 0 <= thr <= 1:
        raise ValueError(f"resample_threshold must be in [0, 1], got {thr}")
    scheme = model.resampling if resampling is None else resampling
    if scheme not in RESAMPLING:
        raise ValueError(f"resampling: {scheme!r} is not one of {RESAMPLING}")
    prior = model.importance_prior if importance_prior is None else importance_prior
    if prior not in IMPORTANCE_PRIORS:
        raise ValueError(f"importance_prior: {prior!r} is not one of {IMPORTANCE_PRIORS}")
    n = 1
    if method == "asr_upf":
        if int(particles) != particles or particles < 2:
            raise ValueError(f"particles must be an integer >= 2, got {particles}")
        n = int(particles)
    if method == "imm_ukf" and model.imm_rates is None:
        raise ValueError(f"model {model.name!r} has no imm_rates: the IMM needs constant switching rates")
    if Q0 is not None:
        Q0 = _positive_array(Q0, (STATE_DIM,), "Q0")
    if R0 is not None:
        R0 = np.asarray(R0, float)
        if R0.shape == (3,):
            R0 = np.append(R0, R0[2])
        R0 = _positive_array(R0, (4,), "R0")
    config = FilterConfig(particles=n, adaptive=method in ("asr_upf", "asr_ukf"),
                          sampling=method == "asr_upf", constant_transitions=method == "imm_ukf",
                          forgetting_factor=b, resample_threshold=thr, resampling=scheme,
                          importance_prior=prior, adapt_after=model.adapt_after,
                          spread_fraction=model.spread_fraction,
                          adapt_q=model.adapt_q)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return HybridEstimator(model, method, config, rng, datum, Q0=Q0, R0=R0)


def _finite_scalar(v, name: str) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {v!r}") from None
    if not np.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


def _finite_array(v, shape: tuple, name: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric") from None
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or infinity: {a.tolist()}")
    return a


def _positive_array(v, shape: tuple, name: str) -> np.ndarray:
    a = _finite_array(v, shape, name)
    if (a <= 0).any():
        raise ValueError(f"{name} variances must be > 0, got {a.tolist()}")
    return a


def _check_measurement(y: Measurement) -> None:
    if not isinstance(y, Measurement):
        raise ValueError(f"y must be a Measurement, got {type(y).__name__}")
    present = np.asarray(y.present, bool)
    values = np.asarray(y.values, float)
    if present.shape != (3,) or values.shape != (3,):
        raise ValueError("Measurement.values and .present must have shape (3,)")
    if not present.any():
        raise ValueError("Measurement has no present rows")
    if present[0] != present[1]:
        raise ValueError("Measurement: latitude and longitude must be present together")
    if not np.isfinite(values[present]).all():
        raise ValueError(f"Measurement contains NaN or infinity: {values.tolist()}")
    if present[0] and not (abs(values[0]) <= 90 and abs(values[1]) <= 180):
        raise ValueError(f"Measurement latitude/longitude out of range: {values[:2].tolist()}")
    if y.R is not None:
        R = np.asarray(y.R, float)
        if R.shape != (3,):
            raise ValueError(f"Measurement.R must be 3 variances [m^2], got shape {R.shape}")
        if (R[present] <= 0).any() or not np.isfinite(R[present]).all():
            raise ValueError(f"Measurement.R must be finite and > 0 for present rows, got {R.tolist()}")
