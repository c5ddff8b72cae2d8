"""Noise of the hybrid filters: process noise from the inputs, and adaptive measurement noise.

**Process noise.** The process model dead-reckons with the measured velocity, so its noise is
the velocity input's noise carried through the model, plus small model-error densities from
the model file (``ProcessNoise``). Per step of ``dt`` and per filter:

* n, e: ``(var_vh T_v + q_horizontal + q_timing V^2) dt`` (``q_timing``: the walk part of the
  fixes' age, :func:`timing_noise`; its white part is the fix's along-track noise, below) with
  ``var_vh`` the velocity noise variance per sample (mean of north and east) and ``T_v`` the
  velocity sample period: a
  sample's error is held for ``T_v``, so position error grows as a random walk of
  ``var_v T_v`` per second. ``q_timing`` [s^2/s] is the diffusion of the data's timing error,
  ``V`` the ground speed: a surveillance fix is stamped when it was sent on, not when it was
  measured (an ADS-B state vector carries a position up to seconds old, and the age wanders
  from one report to the next), so the fixes' along-track error is a slowly varying
  ``V tau`` that is modelled as a random walk of the position the fixes measure, not as white
  noise (fixes with white noise of that size would be averaged, and the track would then lag
  or lead every run of them); only a white part the fixes show is noise of the fix (below). The
  age is a stationary Gauss-Markov process of diffusion
  ``q_timing`` and correlation time ``T_c`` (``process.timing_correlation``; 0: a pure random
  walk): between fixes ``T_f`` apart its change has variance ``q_timing T_c (1 - exp(-T_f /
  T_c))``, which the random walk gives at the rate :func:`timing_rate`, ``q_timing (1 - e^-x)
  / x`` with ``x = T_f / T_c`` (``T_f`` the measured fix period, ``NoiseState.t_f``): fixes much
  closer than ``T_c`` see the full diffusion, fixes far apart (10 s rows) an age change bounded
  by twice the age's variance, whatever their spacing. Diagonal, so on both axes;
* n, e, and d in climb / descent modes, between and after the velocity samples: the samples
  miss the vehicle's acceleration, white of intensity ``q_a`` (``process.acceleration``
  [m^2/s^3]), so a velocity is a Brownian motion between its samples. Interpolated between two
  samples ``h`` apart (the integrated Brownian bridge, ``q_a h^3 / 12`` over the interval) a step
  adds ``q_a h^2 dt / 12``; held ``tau`` s after the last one (a gap without input) it adds
  ``q_a ((tau + dt)^3 - tau^3) / 3``: the held velocity's error grows with its age, and a fix
  after the gap can pull the track back (the smoother spreads the correction over the gap);
* d: climb / descent modes ``(var_vd T_v + q_vertical) dt``; level modes ``q_level dt``;
* psi: ``(q_heading_hold + (a_lat / V)^2) dt`` or ``(q_turning + (a_lat / V)^2) dt``, with
  ``a_lat`` the model's unpredictable lateral acceleration [m/s^2] and V the ground speed: a
  vehicle that slows down (a multicopter stopping at a corner) can leave on any track, and its
  ``psi`` is then free to follow the track row; biases ``q_velocity_bias dt``, ``q_baro_bias dt``;
* omega (the optional turn-rate state): ``q_turn_rate dt`` in every mode (a random walk).

**Adapting Q where it is identifiable.** The adaptive methods estimate the velocity noise
``var_v`` from the velocity samples themselves, from their second divided differences (where
the true velocity is smooth at the sample rate those differences are noise: variance
``var_v (1/h1^2 + (1/h1 + 1/h2)^2 + 1/h2^2)`` for intervals h1, h2). The estimate is the median
of the last ``FilterSettings.velocity_noise_window`` normalised squares over the median of a
chi-square with one degree of freedom, not their mean: where the samples are sparse the
vehicle's own manoeuvres are in those differences too (an airliner entering a 3 deg/s turn
between two velocities 10 s apart gives 12 m/s^2, read as 2,400 m^2/s^2 of noise), and a mean
took them all as noise, so the filter stopped trusting its velocity. Manoeuvre onsets are a
minority of the differences; the median ignores them. Until ``VELOCITY_NOISE_MIN_SAMPLES``
differences the model's ``velocity_var`` stands. That estimate does not involve the fixes at
all, so it cannot trade off against R: Q and R are estimated from different data. The track
row's noise is the same ``var_vh`` divided by the squared ground speed (observation.py).

**Adapting the timing where the fixes show more.** ``q_timing`` is a floor: a source whose
positions are seconds old (a resampled table: the Toulouse calibration flight's 5 s rows carry
positions 1-2 s off their stamps) needs more. The adaptive methods measure it, when the model
has a timing term at all (``q_timing`` > 0: a source that stamps its fixes exactly has none):
between two fixes the fix's displacement less the input's (:func:`observe_fix_position`),
divided by the input's speed, is the age change along the track [s]; across the track the same
quotient holds the fixes' and the input's noise but no age. The age change's variance is the
median of the along-track squares less that of the across-track ones, each over
``CHI2_1_MEDIAN``, over the same window as the velocity noise, less two standard errors (a
lower confidence bound: on the Swiss day's 10 s rows the age change measured, ~0.1 s^2, is
within its noise of the floor's 0.07 s^2, and raising Q to it made those flights 3 % worse);
above ``CRUISE_SPEED`` only, after ``TIMING_MIN_PAIRS`` pairs. Over the fix period ``T_f`` it
gives the walk rate ``var_dtau / T_f``, which replaces :func:`timing_rate` where it is larger. A restart keeps
the measured age change (:func:`carried`): the track restarts, the source's timing does not.

**The white part of the age, along the track in R.** A random walk lets the track follow every
fix; an age that is new at every fix (white: the Swiss day's 10 s rows, an airliner's raw
frames) is better averaged. A white part of variance ``r`` makes two consecutive age changes
anti-correlated, so that the change over two fix intervals, ``gamma_2``, is less than twice the
change over one, ``gamma_1``: ``r = (2 gamma_1 - gamma_2) / 2`` (a walk plus white noise fitted
to the age's variogram at one and two fix intervals). Both are measured as the age change is,
from the same pairs and from the pairs two fixes apart (:func:`observe_fix_position`). The
estimate used is ``WHITE_AGE_CONFIDENCE`` (1) standard error below the point estimate, at least
0 (the two medians taken as independent): with the point estimate itself the Swiss day gained
twice as much, but the noisy take-off's filter and Toulouse's smoother lost 4-7 %; with two
standard errors the Swiss day kept a tenth of the gain (decisions.md M9). The split moves
variance between Q and R; their sum over a fix period stays. :func:`timing_noise` splits the
age change over one fix period ``gamma_1`` (the floor, or the measured change where larger)
into the white part ``r`` (at most ``gamma_1 / 2``), which the fix's along-track row takes as
variance ``r V^2`` (``bank.update`` turns the fix's rows to along and across the input's
direction for it), and the walk ``gamma_1 - 2 r``, which Q takes.
Until measured the age is all walk (M7). A velocity error that grows over the two intervals
raises ``gamma_2`` and so lowers ``r``: an input that drifts keeps the walk.

**Adapting R.** Variational-Bayes adaptive measurement noise (Särkkä & Nummenmaa 2009): per row
(north, east, GNSS up, baro) an inverse-gamma posterior ``IG(alpha, beta)`` on a *scale* ``s``
of a reference variance ``r_ref`` (the variance the measurement reports, else the model's R0),
``R = s r_ref``, with prior weight ``FilterSettings.prior_strength``. Forgetting (the paper's
"fading memory", ``rho = FilterSettings.forgetting_factor``): ``alpha <- rho alpha``,
``beta <- rho beta`` before each update of the row. Update, iterated to its fixed point with
the step's predicted moments (exact for a linear row): ``R = (beta / alpha) r_ref``,
``S = P_zz + R``, posterior residual ``e = R r / S``, posterior spread
``P+_zz = P_zz - P_zz^2 / S``, ``alpha = rho alpha + 1/2``,
``beta = rho beta + (e^2 + P+_zz) / (2 r_ref)``. When the measurement reports its variance, the
scale never goes below the model's ``reported_scale_min`` (1: a receiver that says 2 m is never
trusted to 0.5 m; below 1 for sources whose report is a bound, not an estimate: an ADS-B NACp,
or a fixed guess written by a converter); ``r_max`` caps R. The rows are treated as
independent (diagonal R), as the paper's ``diag(diag(.))``. Where the fix's rows are along and
across the track (the white age above), the north and east scales are those of the along- and
across-track rows, and the white age's ``r V^2`` is a known part of the along-track row's
noise: the update then takes the adapted part's posterior second moment (:func:`vb_update`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import mode_kind
from .dynamics import CRUISE_SPEED, V_MIN
from .filter_config import FilterSettings
from .hybrid_model import HybridModel
from .types import TRACK, TURN_RATE

VB_ITERATIONS = 50  # at most; stops when R changes by less than VB_TOLERANCE
VB_TOLERANCE = 1e-4
VELOCITY_NOISE_MIN_SAMPLES = 5  # second differences before their median replaces the model's velocity_var
CHI2_1_MEDIAN = 0.4549364231195724  # median of a chi-square variable with one degree of freedom
MAX_VELOCITY_NOISE_WINDOW = 10_000  # [samples] cap of the window kept for the median
# relative standard error x sqrt(n) of a variance estimated as the median of n chi-square(1)
# squares over CHI2_1_MEDIAN: 1 / (2 f(m) m), f the chi-square(1) density at its median m
MEDIAN_VARIANCE_SE = 2.3327745748888433
TIMING_CONFIDENCE = 2.0  # standard errors: the age change used is a lower confidence bound
TIMING_MIN_PAIRS = 10  # fix pairs before the measured age change can raise the model's
WHITE_AGE_CONFIDENCE = 1.0  # standard errors: the white age used is this far below its estimate
TIMING_MAX_GAP_S = 30.0  # [s] fixes further apart are not paired
T_V_SMOOTHING = 0.1  # EWMA weight of a new interval in the velocity's and the fixes' period estimates


class NoiseState(NamedTuple):
    """Noise estimates shared by every filter of an estimator.

    alpha, beta (4,): inverse-gamma parameters of the R scale per row (north, east, up, baro);
    var_v (3,): velocity input noise per sample [m^2/s^2]: along and across the track, down
    (north, east, down for differences taken below CRUISE_SPEED; the process noise and the
    track row use the mean of the first two, so the pairing does not matter); n_dd: second
    differences behind var_v (at most the window); t_v: velocity sample period [s]; v_hist
    (3, 4): the last three velocity samples (t, v_n, v_e, v_d), NaN until seen; dd_hist (W, 3):
    the last W normalised squared second differences [m^2/s^2], NaN until seen; t_f: fix period
    [s], NaN until two fixes; t_fix: stamp of the last fix [s], NaN until one; fix_ne (2,): the
    last fix, model frame n, e [m], NaN until one; moved (2,): the input's displacement since
    then [m]; tau_hist (W, 4): the last W squared age changes [s^2] over one fix interval (along,
    across the track), then over two (NaN where the fix before was not paired), NaN until seen,
    behind n_tau; var_dtau: a lower confidence bound of the variance of the fixes' age
    change between fixes [s^2], NaN until ``TIMING_MIN_PAIRS`` (:func:`observe_fix_position`);
    fix_before (2,), moved_before (2,), h_before: the fix before the last (n, e [m], NaN until
    seen), the input's displacement from it to the last one [m] and their interval [s];
    white_tau: the white part of the age [s^2], NaN until ``TIMING_MIN_PAIRS`` pairs two fixes
    apart.
    """

    alpha: np.ndarray
    beta: np.ndarray
    var_v: np.ndarray
    n_dd: int
    t_v: float
    v_hist: np.ndarray
    dd_hist: np.ndarray
    t_f: float = np.nan
    t_fix: float = np.nan
    fix_ne: np.ndarray = np.full(2, np.nan)  # never written in place: the default is shared
    moved: np.ndarray = np.zeros(2)
    tau_hist: np.ndarray = np.full((1, 4), np.nan)
    n_tau: int = 0
    var_dtau: float = np.nan
    fix_before: np.ndarray = np.full(2, np.nan)  # never written in place: the default is shared
    moved_before: np.ndarray = np.zeros(2)
    h_before: float = np.nan
    white_tau: float = np.nan


def initial_noise(model: HybridModel, settings: FilterSettings) -> NoiseState:
    """Prior of the noise estimates. The R scales start at ``max(1, P0 / R0)``: VB must
    converge from above (an R that starts too small pins the state to the first fixes with a
    covariance no later update repairs; one that starts too large only slows the first
    seconds), and no fix is taken as better than the initial position uncertainty P0 until
    the data say so."""
    a0 = settings.prior_strength
    p0 = model.P0[[0, 1, 2, 2]]
    s0 = np.maximum(1.0, p0 / model.R0)
    window = int(min(settings.velocity_noise_window, MAX_VELOCITY_NOISE_WINDOW))
    return NoiseState(np.full(4, a0), a0 * s0, model.velocity_var.astype(float).copy(), 0,
                      model.dt_nominal, np.full((3, 4), np.nan), np.full((max(window, 1), 3), np.nan),
                      tau_hist=np.full((max(window, 1), 4), np.nan))


def carried(fresh: NoiseState, old: NoiseState) -> NoiseState:
    """A restarted filter's noise: ``fresh``, with the age change ``old`` measured (its pairs
    and estimates). The track restarts, the source's timing does not; measured on the
    Toulouse rows (a restart every ~30 s) the estimate otherwise never reached its 10 pairs.
    The rest restarts from the priors: keeping the velocity noise and the sample periods too
    made the Swiss day's filter closer on 40 % of the fixes only (paired, p 2e-5)."""
    return fresh._replace(tau_hist=old.tau_hist, n_tau=old.n_tau, var_dtau=old.var_dtau,
                          white_tau=old.white_tau)


def advance_input(ns: NoiseState, w: np.ndarray, dt: float) -> NoiseState:
    """The input velocity w (2,) [m/s] (model frame n, e) held over dt [s]: the displacement
    the next fix is compared with (:func:`observe_fix_position`)."""
    if not np.isfinite(ns.fix_ne[0]) or dt <= 0:
        return ns
    return ns._replace(moved=ns.moved + w[:2] * dt)


def observe_fix_position(ns: NoiseState, t: float, ne: np.ndarray) -> NoiseState:
    """A fix at ``t`` [s] at ne (2,) [m] (model frame); call before :func:`observe_fix`, and
    only for an adaptive method of a model with a timing term (the step decides).

    The fix's displacement from the last one, less the input's (``moved``), split along and
    across the input's direction and divided by its speed, is the change of the fixes' age
    along the track [s] (plus the fixes' noise and the input's error, on both axes). Its variance
    is the median of the along-track squares less that of the across-track ones, each over the
    median of a chi-square with one degree of freedom (the module docstring's median estimate),
    less ``TIMING_CONFIDENCE`` standard errors of that difference (``MEDIAN_VARIANCE_SE``, the
    two medians taken as independent), and at least 0: the model's floor is raised only by
    what the data show with confidence. Pairs below ``CRUISE_SPEED`` or more than
    ``TIMING_MAX_GAP_S`` apart are not used. The same from the fix before the last gives the
    change over two intervals, and with it the white part of the age (module docstring)."""
    h = t - ns.t_fix
    ne = np.asarray(ne, float)[:2].copy()
    ns2 = ns._replace(fix_ne=ne, moved=np.zeros(2), fix_before=ns.fix_ne, moved_before=ns.moved, h_before=h)
    if not (np.isfinite(ns.fix_ne[0]) and 0.0 < h <= TIMING_MAX_GAP_S):
        return ns2._replace(fix_before=np.full(2, np.nan))
    one = _age_change_squares(ne - ns.fix_ne, ns.moved, h)
    if one is None:
        return ns2
    two = None
    if np.isfinite(ns.fix_before[0]):
        two = _age_change_squares(ne - ns.fix_before, ns.moved + ns.moved_before, h + ns.h_before)
    hist = np.concatenate([ns.tau_hist[1:], np.r_[one, two if two is not None else (np.nan, np.nan)][None]])
    n_tau = min(ns.n_tau + 1, hist.shape[0])
    if n_tau < TIMING_MIN_PAIRS:
        return ns2._replace(tau_hist=hist, n_tau=n_tau)
    g1, se1 = _age_change_variance(hist[-n_tau:, :2])
    var_dtau = max(0.0, g1 - TIMING_CONFIDENCE * se1)
    pairs_two = hist[-n_tau:, 2:]
    pairs_two = pairs_two[np.isfinite(pairs_two[:, 0])]
    white_tau = ns.white_tau
    if pairs_two.shape[0] >= TIMING_MIN_PAIRS:
        g2, se2 = _age_change_variance(pairs_two)
        se = 0.5 * float(np.hypot(2.0 * se1, se2))  # of (2 g1 - g2) / 2, the two taken as independent
        white_tau = max(0.0, (2.0 * g1 - g2) / 2.0 - WHITE_AGE_CONFIDENCE * se)
    return ns2._replace(tau_hist=hist, n_tau=n_tau, var_dtau=var_dtau, white_tau=white_tau)


def _age_change_squares(d_fix: np.ndarray, d_input: np.ndarray, h: float) -> np.ndarray | None:
    """The fixes' displacement d_fix (2,) [m] less the input's d_input (2,) [m] over h [s],
    squared along and across the input's direction after division by its speed: (2,) [s^2];
    None below ``CRUISE_SPEED``."""
    speed = float(np.hypot(*d_input)) / h
    if speed < CRUISE_SPEED:
        return None
    along = d_input / (speed * h)  # (2,) unit
    dp = (d_fix - d_input) / speed  # (2,) [s]
    return np.array([dp @ along, dp[1] * along[0] - dp[0] * along[1]]) ** 2


def _age_change_variance(sq: np.ndarray) -> tuple[float, float]:
    """Squares (k, 2) along, across [s^2] -> the age change's variance (the difference of their
    median estimates) [s^2] and its standard error [s^2]."""
    med = np.median(sq, axis=0) / CHI2_1_MEDIAN  # (2,) along, across [s^2]
    se = MEDIAN_VARIANCE_SE * float(np.hypot(*med)) / np.sqrt(sq.shape[0])  # the two taken as independent
    return float(med[0] - med[1]), se


def observe_velocity(ns: NoiseState, t: float, v: np.ndarray, settings: FilterSettings,
                     adaptive: bool) -> NoiseState:
    """A new velocity sample (t [s], v (3,) local NED): period estimate, and var_v if adaptive.

    Repeated values (a forward-filled, stale sample) are skipped: they carry no new noise.
    """
    hist = ns.v_hist
    if np.isfinite(hist[-1, 0]) and (t <= hist[-1, 0] or np.array_equal(v, hist[-1, 1:])):
        return ns
    hist = np.vstack([hist[1:], np.r_[t, v]])
    t_v = ns.t_v
    if np.isfinite(hist[-2, 0]):
        t_v = _smoothed_period(t_v, hist[-1, 0] - hist[-2, 0])
    if not (adaptive and np.isfinite(hist[0, 0])):
        return ns._replace(t_v=t_v, v_hist=hist)
    dd_hist = np.concatenate([ns.dd_hist[1:], normalised_second_differences(hist)[None]])  # (W, 3)
    n_dd = min(ns.n_dd + 1, dd_hist.shape[0])
    var_v = ns.var_v
    if n_dd >= VELOCITY_NOISE_MIN_SAMPLES:
        var_v = _column_medians(dd_hist[-n_dd:]) / CHI2_1_MEDIAN
    return ns._replace(var_v=var_v, n_dd=n_dd, t_v=t_v, v_hist=hist, dd_hist=dd_hist)


def _column_medians(a: np.ndarray) -> np.ndarray:
    """``np.median(a, axis=0)`` of a (k, c), k >= 1, to the bit (the mean of the two middle values
    when k is even; NaN in a column gives NaN), without its wrapper's cost: it ran every step."""
    s = np.sort(a, axis=0)
    k = s.shape[0]
    mid = s[k // 2] if k % 2 else (s[k // 2 - 1] + s[k // 2]) / 2.0
    return np.where(np.isnan(s[-1]), np.nan, mid)


def normalised_second_differences(hist: np.ndarray) -> np.ndarray:
    """Squared second divided differences of three velocity samples ``hist`` (3, 4) rows (t [s],
    v_n, v_e, v_d [m/s]) over their noise gain: (3,) [m^2/s^2], each an estimate of the noise
    variance of one axis. Horizontally in speed and track (the track's difference times the
    middle speed): a steady turn or a constant acceleration then differs by nothing, where in
    north / east a 3 deg/s turn sampled every 10 s differs by 6 m/s^2. Below ``CRUISE_SPEED`` the
    track means nothing and north / east are used. Last axis: down."""
    h1, h2 = hist[1, 0] - hist[0, 0], hist[2, 0] - hist[1, 0]
    gain = 1.0 / h1**2 + (1.0 / h1 + 1.0 / h2) ** 2 + 1.0 / h2**2  # [1/s^2]
    speed = np.hypot(hist[:, 1], hist[:, 2])  # (3,)
    v = hist[:, 1:]
    if speed.min() >= CRUISE_SPEED:
        track = np.unwrap(np.arctan2(hist[:, 2], hist[:, 1]))
        v = np.column_stack([speed, speed[1] * track, hist[:, 3]])  # (3, 3): along, across [m/s], down
    dd = (v[2] - v[1]) / h2 - (v[1] - v[0]) / h1  # (3,) [m/s^2]
    return dd * dd / gain


def observe_fix(ns: NoiseState, t: float) -> NoiseState:
    """A fix at ``t`` [s]: the fix period estimate ``t_f`` [s], an EWMA (weight ``T_V_SMOOTHING``)
    of the intervals from the first one on; a stamp at or before the last fix's changes nothing."""
    if np.isfinite(ns.t_fix) and t > ns.t_fix:
        return ns._replace(t_f=_smoothed_period(ns.t_f, t - ns.t_fix), t_fix=t)
    return ns._replace(t_fix=t)


def _smoothed_period(period: float, interval: float) -> float:
    """A sample period estimate [s] after one more ``interval`` [s]: the EWMA of weight
    ``T_V_SMOOTHING``, started at the first interval when there is no estimate yet (NaN)."""
    if not np.isfinite(period):
        return interval
    return (1 - T_V_SMOOTHING) * period + T_V_SMOOTHING * interval


def timing_rate(q: float, t_c: float, t_f: float) -> float:
    """Rate [s^2/s] of the timing random walk for fixes ``t_f`` [s] apart: over ``t_f`` it adds
    the variance of the change of a Gauss-Markov age of diffusion ``q`` [s^2/s] and correlation
    time ``t_c`` [s] (module docstring); ``q`` itself without a correlation time or a period."""
    if t_c <= 0.0 or not np.isfinite(t_f) or t_f <= 0.0:
        return q
    x = t_f / t_c
    return q * -np.expm1(-x) / x


def timing_noise(ns: NoiseState, model: HybridModel) -> tuple[float, float]:
    """The fixes' age as (walk rate [s^2/s] for Q, white part [s^2] for the fix's along-track
    row) (module docstring): the change over one fix period, the floor's or the measured one
    where larger, less twice the white part measured (at most half of it). Without a fix period
    yet: the floor's rate and no white part; a model without a timing term has neither."""
    p = model.process
    rate = timing_rate(p.timing, p.timing_correlation, ns.t_f)
    if p.timing <= 0 or not (np.isfinite(ns.t_f) and ns.t_f > 0):
        return rate, 0.0
    change = rate * ns.t_f  # [s^2] over one fix period
    if np.isfinite(ns.var_dtau):
        change = max(change, ns.var_dtau)  # the age change the fixes show, where larger
    white = min(ns.white_tau, 0.5 * change) if np.isfinite(ns.white_tau) else 0.0
    return (change - 2.0 * white) / ns.t_f, white


def held_velocity_variance(q_a: float, dt: float, held_s: float, span_s: float) -> float:
    """Position variance [m^2] a step of dt [s] adds per axis from the velocity's error between
    and after its samples (module docstring): interpolated between two samples ``span_s`` [s]
    apart (``span_s`` > 0), else held, ``held_s`` [s] after its sample at the step's start
    (0: the sample is at the start); ``q_a`` [m^2/s^3]."""
    if span_s > 0.0:
        return q_a * span_s**2 * dt / 12.0
    return q_a * ((held_s + dt) ** 3 - held_s**3) / 3.0


def process_noise(ns: NoiseState, model: HybridModel, kind: np.ndarray, dt: float, speed: float,
                  held_s: float = 0.0, span_s: float = 0.0) -> np.ndarray:
    """Process noise variances (B, n) over dt [s] for filters in modes of kinds (B,) (mode_kind.py);
    ``speed`` [m/s] is the ground speed of the step's input; ``held_s``, ``span_s`` [s] how the
    step's velocity was read (:func:`held_velocity_variance`)."""
    p, layout = model.process, model.layout
    B = kind.shape[0]
    q = np.zeros((B, layout.dim))
    var_vh = 0.5 * (ns.var_v[0] + ns.var_v[1])
    held = held_velocity_variance(p.acceleration, dt, held_s, span_s)
    timing = timing_noise(ns, model)[0]  # [s^2/s]
    q[:, 0] = q[:, 1] = (var_vh * ns.t_v + p.horizontal + timing * speed**2) * dt + held
    q[:, 2] = np.where(mode_kind.level(kind), p.level * dt, (ns.var_v[2] * ns.t_v + p.vertical) * dt + held)
    lateral = (p.lateral_acceleration / max(speed, V_MIN)) ** 2  # a slow vehicle turns at will
    q[:, 3] = (np.where(mode_kind.turning(kind), p.turning, p.heading_hold) + lateral) * dt
    if layout.has("omega"):
        q[:, layout.index("omega")] = p.turn_rate * dt
    if layout.has("bv_n"):
        q[:, layout.indices_of(("bv_n", "bv_e", "bv_d"))] = p.velocity_bias * dt
    if layout.has("b_baro"):
        q[:, layout.index("b_baro")] = p.baro_bias * dt
    return np.maximum(q, 1e-18)


def reference_variances(model: HybridModel, reported: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(m,) reference variance per row: what the measurement reports, else the model's R0
    (NaN for the track and turn-rate rows, whose noise comes from the inputs')."""
    ref = np.full(rows.size, np.nan)
    for k, r in enumerate(rows):
        if r in (TRACK, TURN_RATE):
            continue
        rep = reported[r]
        ref[k] = rep if np.isfinite(rep) and rep > 0 else model.R0[r]
    return ref


def measurement_variances(ns: NoiseState, model: HybridModel, rows: np.ndarray, ref: np.ndarray,
                          reported: np.ndarray, speeds: dict, adaptive: bool) -> np.ndarray:
    """Current noise variance (m,) of each row (before this step's VB update); ``speeds``
    maps TRACK and TURN_RATE to the ground speed [m/s] their noise is divided by."""
    R = np.empty(rows.size)
    for k, r in enumerate(rows):
        if r == TRACK:
            R[k] = 0.5 * (ns.var_v[0] + ns.var_v[1]) / speeds[TRACK] ** 2
            continue
        if r == TURN_RATE:
            R[k] = model.acceleration_var / speeds[TURN_RATE] ** 2
            continue
        s = ns.beta[r] / ns.alpha[r] if adaptive else 1.0
        R[k] = _bounded(s, ref[k], np.isfinite(reported[r]) and reported[r] > 0, model.r_max[r],
                        model.reported_scale_min)
    return R


def vb_update(ns: NoiseState, model: HybridModel, settings: FilterSettings, rows: np.ndarray, ref: np.ndarray,
              reported: np.ndarray, r: np.ndarray, Pzz: np.ndarray,
              known: np.ndarray | None = None) -> tuple[NoiseState, np.ndarray]:
    """VB update of the R scales of ``rows`` (module docstring); the track and turn-rate rows are not adapted.

    ref (m,) reference variances, r (m,) innovations, Pzz (m,) predicted spread of the rows;
    known (m,) a further noise variance of the rows that is not adapted (the white age along the
    track), independent of the adapted one: the update takes the adapted part's posterior second
    moment, ``e^2 + R (S - R) / S`` with ``e = R r / S`` and ``S = Pzz + R + known``. Returns the
    new state and the adapted variances (m,) (the rows' noise is these plus ``known``).
    """
    rho = settings.forgetting_factor
    alpha, beta = ns.alpha.copy(), ns.beta.copy()
    R_out = np.empty(rows.size)
    for k, row in enumerate(rows):
        if row in (TRACK, TURN_RATE):
            R_out[k] = np.nan
            continue
        has_report = bool(np.isfinite(reported[row]) and reported[row] > 0)
        a = rho * alpha[row] + 0.5
        b0 = rho * beta[row]
        floor = model.reported_scale_min
        R = _bounded(beta[row] / alpha[row], ref[k], has_report, model.r_max[row], floor)
        c = 0.0 if known is None else float(known[k])
        for _ in range(VB_ITERATIONS):
            S = Pzz[k] + R + c
            e = R * r[k] / S
            post = Pzz[k] - Pzz[k] ** 2 / S + c * (R - Pzz[k]) / S  # = R (S - R) / S
            b = b0 + 0.5 * (e * e + post) / ref[k]
            R_new = _bounded(b / a, ref[k], has_report, model.r_max[row], floor)
            converged = abs(R_new - R) <= VB_TOLERANCE * R
            R = R_new
            if converged:
                break
        alpha[row], beta[row] = a, b
        R_out[k] = R
    return ns._replace(alpha=alpha, beta=beta), R_out


def _bounded(scale: float, ref: float, has_report: bool, r_max: float, floor: float) -> float:
    s = max(scale, floor) if has_report else scale
    return float(min(s * ref, max(r_max, ref)))

