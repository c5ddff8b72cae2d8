"""The estimators behind one interface: hybrid ASR-UPF (particles over mode histories, rbpf.py),
hybrid SR-UKF (the paper's baseline), adaptive hybrid SR-UKF and IMM-UKF (imm.py).

    est = make_estimator(load_model(), "asr_upf", particles=300, seed=0)
    est.initialize_from_fix(t0, Measurement.fix(lat, lon, h), u0)
    estimate = est.step(t, u, y)      # y: Measurement or None

The filter itself is the pure function :func:`step` over an :class:`EstimatorState`;
:class:`HybridEstimator` is a thin wrapper that holds the state and checks its inputs. With
``record_transitions`` on, every estimate also carries the step's
``smoother_forward.Transition`` (``Estimate.transition``), which a ``smoother.SmoothingRecorder``
turns into a smoothed track.
Time ``t`` [s] is any monotonic clock; steps take ``dt = t - t_prev``. Inputs ``u`` (6,) are in
the aircraft's local NED axes. The same seed gives bit-identical output.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from . import bank, imm, kernels, noise, rbpf
from .dynamics import input_map
from .filter_config import RESAMPLING, FilterConfig
from .geodesy import Datum, ned_to_geodetic, projection_to_ned
from .hybrid_model import HybridModel
from .linalg import chol_psd
from .methods import METHODS
from .observation import Observer
from .types import INPUT_DIM, Estimate, Measurement


class EstimatorState(NamedTuple):
    """Everything an estimator carries between steps."""

    t: float
    bank: imm.GaussianBank | rbpf.ParticleBank
    noise: noise.NoiseState
    x: np.ndarray  # (n,) last fused estimate
    P: np.ndarray  # (n, n)
    n_fallback: int


class StepResult(NamedTuple):
    output: imm.StepOutput
    v_ned: np.ndarray  # (3,) bias-corrected ground velocity in the model frame's axes [m/s]


def initial_state(model: HybridModel, cfg: FilterConfig, t: float, x0: np.ndarray,
                  P0: np.ndarray) -> EstimatorState:
    S0 = chol_psd(P0)
    b = imm.initial(model, x0, S0) if cfg.particles is None else rbpf.initial(model, x0, S0)
    return EstimatorState(t, b, noise.initial_noise(model, cfg.settings), x0.copy(), P0.copy(), 0)


def step_context(model: HybridModel, observer: Observer, state: EstimatorState, u: np.ndarray,
                 dt: float, held_s: float = 0.0, span_s: float = 0.0) -> bank.StepContext:
    """Input maps at the step's midpoint and end, from the last estimate moved by the input;
    ``held_s``, ``span_s`` [s]: how the velocity was read (``bank.StepContext``)."""
    return _maps(model, observer, state, u, dt)._replace(held_s=held_s, span_s=span_s)


def _ground_velocity(model: HybridModel, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The input's velocity (3,) [m/s], local NED, less the estimate ``x``'s velocity biases."""
    layout = model.layout
    return u[:3] - (x[layout.indices_of(("bv_n", "bv_e", "bv_d"))] if layout.has("bv_n") else 0.0)


def _maps(model: HybridModel, observer: Observer, state: EstimatorState, u: np.ndarray,
          dt: float) -> bank.StepContext:
    x = state.x
    v = _ground_velocity(model, x, u)
    if kernels.enabled() and model.projection == "tangent_plane":  # the same maps, compiled
        maps = np.empty((3, 3, 3))
        kernels.input_maps(np.ascontiguousarray(x[:3], float), np.ascontiguousarray(v, float), float(dt),
                           bank.datum_frame(observer.datum), maps)
        return bank.StepContext(u, dt, maps[1] if dt > 0 else maps[0], maps[2] if dt > 0 else maps[0])
    lat, lon, h = observer.geodetic(x)
    A0 = input_map(model.projection, lat, lon, h, observer.datum)
    w = A0 @ v

    def at(frac):
        p = x.copy()
        p[:3] += frac * dt * w
        lat, lon, h = observer.geodetic(p)
        return input_map(model.projection, lat, lon, h, observer.datum)

    return bank.StepContext(u, dt, at(0.5) if dt > 0 else A0, at(1.0) if dt > 0 else A0)


def _fix_ne(model: HybridModel, observer: Observer, y: Measurement, x: np.ndarray) -> np.ndarray:
    """The fix of ``y`` in the model frame, n, e (2,) [m], at the estimate ``x``'s height."""
    h = float(observer.geodetic(x)[2])
    n, e, _ = projection_to_ned(model.projection)(y.lat_deg, y.lon_deg, h, observer.datum)
    return np.array([float(n), float(e)])


def step(model: HybridModel, observer: Observer, cfg: FilterConfig, state: EstimatorState, t: float,
         u: np.ndarray, y: Measurement | None, gate: float | None, rng: np.random.Generator,
         record: bool = False, held_s: float = 0.0, span_s: float = 0.0):
    """One estimator step from ``state`` to time t; returns ``(state, StepResult)``. Pure but for rng.
    ``record``: ``StepResult.output.transition`` holds what the smoother needs of the step;
    ``held_s``, ``span_s``: how the velocity was read (``HybridEstimator.step``)."""
    dt = t - state.t
    ctx = step_context(model, observer, state, u, dt, held_s, span_s)
    ns = state.noise
    if y is not None and y.velocity is not None:
        ns = noise.observe_velocity(ns, t, y.velocity, cfg.settings, cfg.adaptive)
    measures_timing = cfg.adaptive and model.process.timing > 0  # the fixes' age change (noise.py)
    if measures_timing:
        ns = noise.advance_input(ns, ctx.A_mid @ _ground_velocity(model, state.x, u), dt)
    if y is not None and math.isfinite(y.lat_deg):
        if measures_timing:
            ns = noise.observe_fix_position(ns, t, _fix_ne(model, observer, y, state.x))
        ns = noise.observe_fix(ns, t)
    if y is not None and not model.track_measurement and y.velocity is not None:
        y = dataclasses.replace(y, velocity=None)
        y = None if y.rows.size == 0 else y
    if isinstance(state.bank, rbpf.ParticleBank):
        b, ns, out = rbpf.step(model, observer, cfg, state.bank, ns, ctx, y, gate, rng, record)
    else:
        b, ns, out = imm.step(model, observer, cfg, state.bank, ns, ctx, y, gate, record)
    v = _ground_velocity(model, out.x, u)
    new = EstimatorState(t, b, ns, out.x, out.P, state.n_fallback + out.n_fallback)
    return new, StepResult(out, ctx.A_end @ v)


class HybridEstimator:
    """A hybrid estimator over the modes of ``model`` (see ``make_estimator``)."""

    def __init__(self, model: HybridModel, cfg: FilterConfig, rng: np.random.Generator, datum: Datum):
        self.model = model
        self.method = cfg.method
        self.cfg = cfg
        self.rng = rng
        self.datum = datum
        self.mode_names = model.mode_names
        self.observer = Observer(datum, model.projection, model.layout)
        self.state: EstimatorState | None = None
        self.last: Estimate | None = None
        self.record_transitions = False  # estimates carry their step's smoother_forward.Transition

    @property
    def initialized(self) -> bool:
        return self.state is not None

    @property
    def t(self) -> float | None:
        return None if self.state is None else self.state.t

    @property
    def downdate_fallbacks(self) -> int:
        return 0 if self.state is None else self.state.n_fallback

    def initialize(self, t: float, x0, P0=None) -> None:
        """Start at time t [s] from x0 (n,) (layout order) and P0 (n, n) (default: the model's P0)."""
        n = self.model.layout.dim
        t = _finite_scalar(t, "t")
        x0 = _finite_array(x0, (n,), "x0").copy()
        self.model.layout.normalize(x0)
        P0 = np.diag(self.model.P0) if P0 is None else _finite_array(P0, (n, n), "P0")
        if not np.allclose(P0, P0.T) or np.linalg.eigvalsh(P0).min() <= 0:
            raise ValueError("P0 must be symmetric positive definite")
        self.state = initial_state(self.model, self.cfg, t, x0, P0)
        self.last = None

    @property
    def source_noise(self) -> noise.NoiseState | None:
        """The noise estimates (None before :meth:`initialize`), for a restart's
        :meth:`adopt_source_noise`."""
        return None if self.state is None else self.state.noise

    def adopt_source_noise(self, old: noise.NoiseState) -> None:
        """After :meth:`initialize`: take what ``noise.carried`` keeps (the measured age change)
        from ``old``, the noise of a stopped filter of the same sources (a restart)."""
        if self.state is None:
            raise ValueError("estimator not initialised: call initialize() or initialize_from_fix() first")
        self.state = self.state._replace(noise=noise.carried(self.state.noise, old))

    def initialize_from_fix(self, t: float, y: Measurement, u) -> None:
        """Start from a fix with a height (position) and the inputs' velocity (azimuth = its track)."""
        _check_measurement(y)
        if not (y.has_fix and np.isfinite(y.h_m)):
            raise ValueError("initialize_from_fix needs a fix with latitude, longitude and height")
        u = _finite_array(u, (INPUT_DIM,), "u")
        to_ned = projection_to_ned(self.model.projection)
        n, e, d = to_ned(y.lat_deg, y.lon_deg, y.h_m, self.datum)
        w = input_map(self.model.projection, y.lat_deg, y.lon_deg, y.h_m, self.datum) @ u[:3]
        x0 = np.zeros(self.model.layout.dim)
        x0[:4] = n, e, d, np.arctan2(w[1], w[0])
        self.initialize(t, x0)

    def step(self, t: float, u, y: Measurement | None = None, gate: float | None = None,
             held_s: float = 0.0, span_s: float = 0.0) -> Estimate:
        """Advance to time t [s] with inputs u (6,) and an optional measurement.

        ``span_s`` [s]: the velocity in u is interpolated between two samples that far apart;
        else (``span_s`` 0) it is held, ``held_s`` [s] after its sample (a gap without input;
        0: a sample at the step's start). Either way the position's process noise is widened by
        the vehicle's acceleration the samples miss (``noise.held_velocity_variance``; zero
        when the model's ``process.acceleration`` is).

        ``gate``: probability in (0, 1) of rejecting a consistent measurement: one whose NIS
        exceeds the chi-square quantile ``1 - gate`` of its rows is not fused
        (``diagnostics["rejected"]``); None fuses every measurement. Raises ``ValueError`` on
        bad input (NaN/inf, wrong shape, time going backwards, not initialised); the state is
        left untouched then.
        """
        if self.state is None:
            raise ValueError("estimator not initialised: call initialize() or initialize_from_fix() first")
        t = _finite_scalar(t, "t")
        if t < self.state.t:
            raise ValueError(f"time went backwards: t={t} < previous t={self.state.t} "
                             f"(dt={t - self.state.t:.6g} s)")
        u = _finite_array(u, (INPUT_DIM,), "u")
        if y is not None:
            _check_measurement(y)
        if gate is not None and not 0 < gate < 1:
            raise ValueError(f"gate must be a probability in (0, 1), got {gate}")
        held_s, span_s = _finite_scalar(held_s, "held_s"), _finite_scalar(span_s, "span_s")
        if held_s < 0 or span_s < 0:
            raise ValueError(f"held_s and span_s must be >= 0, got {held_s}, {span_s}")
        state, res = step(self.model, self.observer, self.cfg, self.state, t, u, y, gate, self.rng,
                          self.record_transitions, held_s, span_s)
        out = res.output
        transition = out.transition
        if transition is not None and self.last is None:  # the first step leaves the initial state
            transition = transition._replace(start=True)
        if not (np.isfinite(out.x).all() and np.isfinite(out.P).all()):
            raise FloatingPointError("estimator produced a non-finite state; this is a bug, please report it")
        self.state = state
        self.last = Estimate(
            t=t, x=out.x, P=out.P, mode_probabilities=out.alpha, map_mode=int(np.argmax(out.alpha)),
            mode_names=self.mode_names, state_names=self.model.layout.names, v_ned=res.v_ned,
            innovation_nis=out.nis,
            diagnostics={"n_eff": out.n_eff, "downdate_fallbacks": state.n_fallback,
                         "rejected": out.rejected, "refused": out.refused, "rows": out.n_rows,
                         "particles": 0 if self.cfg.particles is None else int(state.bank.x.shape[0])},
            transition=transition,
        )
        return self.last


def make_estimator(model: HybridModel, method: str = "asr_upf", particles: int = 300,
                   seed: int | np.random.Generator | None = 0, datum: Datum | None = None,
                   forgetting_factor: float | None = None, resampling: str | None = None,
                   record_transitions: bool = False) -> HybridEstimator:
    """Build an estimator.

    method: one of ``METHODS``; particles: the budget of mode histories for ``asr_upf``
    (ignored by the others); seed: int or ``numpy.random.Generator``; datum: overrides the model
    file's datum; forgetting_factor, resampling override the model file's filter section;
    record_transitions: every estimate carries what the smoother needs (``smoother.py``).
    The filter's settings (``filter_config.FilterConfig``) start from the model file's
    (``model.filter_defaults``); the model's own (noise, states) are changed with
    ``dataclasses.replace(model, ...)``.
    """
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not one of {METHODS}")
    datum = datum if datum is not None else model.datum
    if datum is None:
        raise ValueError("no datum: the model file has none, pass datum=Datum(lat, lon, h)")
    changes: dict[str, Any] = {}  # to the model file's filter settings
    if forgetting_factor is not None:
        if not 0 < forgetting_factor <= 1:
            raise ValueError(f"forgetting_factor must be in (0, 1], got {forgetting_factor}")
        changes["forgetting_factor"] = float(forgetting_factor)
    if resampling is not None:
        if resampling not in RESAMPLING:
            raise ValueError(f"resampling: {resampling!r} is not one of {RESAMPLING}")
        changes["resampling"] = resampling
    n: int | None = None  # a Gaussian bank
    if method == "asr_upf":
        if int(particles) != particles or particles < 2:
            raise ValueError(f"particles must be an integer >= 2, got {particles}")
        n = int(particles)
    if method == "imm_ukf" and model.imm_rates is None:
        raise ValueError(f"model {model.name!r} has no imm_rates: the IMM needs constant switching rates")
    settings = dataclasses.replace(model.filter_defaults, **changes)
    cfg = FilterConfig(method, n, adaptive=method in ("asr_upf", "asr_ukf"),
                       constant_rates=method == "imm_ukf", settings=settings)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    warm_up()
    est = HybridEstimator(model, cfg, rng, datum)
    est.record_transitions = record_transitions
    return est


def make_recording_estimator(*args: Any, **kwargs: Any) -> HybridEstimator:
    """``make_estimator`` with ``record_transitions=True``: every estimate carries what the
    smoothers need (the replay's ``--smooth``, the node's fixed lag, ``shepf-adsb --smooth``)."""
    kwargs["record_transitions"] = True
    return make_estimator(*args, **kwargs)


_warm = False


def warm_up() -> float:
    """Step a throw-away particle estimator and a Gaussian one once, with every measurement row,
    so that no first-call cost (numba dispatch, numpy / scipy set-up) lands in a live step.

    The compiled kernels themselves are compiled, or loaded from numba's cache, when
    ``core.kernels`` is imported (this module imports it). Called where a start is: the
    estimator node's constructor (before its first tick, so that the tick that starts the
    filter does not pay it), the replay's start, and :func:`make_estimator`; never on import
    (the MAVLink bridge, the parameter schema and the replay's argument parsing load no model
    and step no filter). Only the first call does anything. Returns the seconds it took.
    """
    global _warm
    if _warm:
        return 0.0
    _warm = True
    import time

    from .model_file import load_model

    t0 = time.perf_counter()
    model = load_model()
    if model.datum is None:  # pragma: no cover - the packaged model has a datum
        return 0.0
    lat, lon, h = (float(v) for v in ned_to_geodetic(25.0, -31.0, -18.0, model.datum))
    u = np.array([-40.0, 70.0, 3.0, 0.5, 0.3, 0.0])
    y = (Measurement.fix(lat, lon, h).merge(Measurement.baro(h + 3.0)).merge(Measurement.track(u[:3]))
         .merge(Measurement.imu(u[3:])))
    for cfg in (FilterConfig("asr_upf", 8, True, False, model.filter_defaults),
                FilterConfig("asr_ukf", None, True, False, model.filter_defaults)):
        est = HybridEstimator(model, cfg, np.random.default_rng(0), model.datum)
        est.initialize_from_fix(0.0, y, u)
        for k in (1, 2):
            est.step(0.1 * k, u, y, gate=1e-3)
    return time.perf_counter() - t0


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


def _check_measurement(y: Measurement) -> None:
    if not isinstance(y, Measurement):
        raise ValueError(f"y must be a Measurement, got {type(y).__name__}")
    if y.rows.size == 0:
        raise ValueError("Measurement has no rows (no fix, no altitude, no velocity)")
    if y.has_fix:
        in_range = abs(y.lat_deg) <= 90 and abs(y.lon_deg) <= 180
        if not (np.isfinite([y.lat_deg, y.lon_deg]).all() and in_range):
            raise ValueError(f"Measurement latitude/longitude out of range: {[y.lat_deg, y.lon_deg]}")
        if np.isinf(y.h_m):
            raise ValueError(f"Measurement height must be finite or NaN (none), got {y.h_m}")
    elif not np.isnan(y.lon_deg):
        raise ValueError("Measurement: latitude and longitude must be present together")
    if np.isinf(y.baro_m):
        raise ValueError(f"Measurement altitude must be finite, got {y.baro_m}")
    for name, var in (("fix_var", y.fix_var), ("baro_var", y.baro_var)):
        if var is None:
            continue
        v = np.atleast_1d(np.asarray(var, float))
        if (np.isfinite(v) & (v <= 0)).any() or np.isinf(v).any():
            raise ValueError(f"Measurement.{name} must be > 0 (or NaN: not reported), got {v.tolist()}")
    if y.fix_var is not None and np.asarray(y.fix_var).shape != (3,):
        raise ValueError("Measurement.fix_var must have 3 variances [m^2] (north, east, up)")
    if y.velocity is not None:
        v = np.asarray(y.velocity, float)
        if v.shape != (3,) or not np.isfinite(v).all():
            raise ValueError(f"Measurement.velocity must be 3 finite values [m/s], got {y.velocity!r}")
