"""The accuracy limit on a simulated flight: a Kalman filter and RTS smoother that know the
simulator's true noise statistics (numpy only; independent of the product's filter code).

Frame: the exact WGS-84 local tangent plane, NED at ``flight.datum`` (``map_ned``), the frame of
``flight.x_true``. The 13 states (``STATE_NAMES``):

====  =======  ====================================================================
idx   name     meaning
====  =======  ====================================================================
0-2   p        position n, e, d [m], datum NED
3-5   v        velocity [m/s], datum NED axes
6-8   b_v      velocity-sensor bias [m/s], the sensor's (local NED) axes
9-11  b_a      accelerometer bias [m/s^2], local NED axes
12    b_h      barometric bias [m]
====  =======  ====================================================================

Model, exactly as :mod:`shepf_ros.sim.simulator` generates the samples (``R`` the rotation local
NED -> datum NED at the filter's predicted position, :func:`geodesy.rotate_local_ned_to_datum`):

* input: the IMU sample ``a`` (local axes) is held until the next one;
  ``v' = v + R (a - b_a) dt``, ``p' = p + v dt + R (a - b_a) dt^2 / 2``. Its white noise
  ``sigma_a`` enters as a held acceleration: per step of the IMU period ``T`` the exact
  ``sigma_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]`` per axis; a step of another length dt gets
  ``sigma_a^2 T [[dt^3/4, dt^2/2], [dt^2/2, dt]]`` (the same per step of length T, and the right
  velocity variance summed over one hold; only with stamp jitter do steps differ from T).
  Without an IMU (``imu_rate_hz == 0``) a constant-velocity model with white acceleration of
  spectral density ``accel_psd`` (see :func:`default_accel_psd`) replaces it.
* velocity sample: ``R^T v + b_v + N(0, sigma_v^2 I)``;
* fix: converted to datum NED with :func:`geodesy.geodetic_to_ned`, ``p`` plus noise of covariance
  ``R diag(sigma_h^2, sigma_h^2, sigma_vert^2) R^T`` (drawn in local north, east, up metres);
* baro: ``h(p) + b_h + N(0, sigma_baro^2)``, ``h`` the geodetic height (EKF row, linearised at the
  predicted position; the Jacobian is the local up direction in datum axes).

Time grid: every distinct sample stamp (exact float equality, as :mod:`shepf_ros.sim.runner`
ticks), so stamps such as 7.0 and 7.000000000000001 are two steps, one ~1e-15 s long.

Biases are constant. The statistics come from ``flight.config`` only, never from the realised
per-run values in ``flight.true_noise`` (those are what the filter estimates). A state with zero
prior variance (a zero bias sigma, or ``b_a`` without an IMU) is known: its variance stays exactly
zero, and the smoother leaves it out of its gain.

Known approximation: holding the IMU sample over a step ignores the change of the true
acceleration within it (``(da/dt) dt^2 / 2`` per step, ~2e-3 m/s in the 5 s roll-in of the default
flight). On full-length flights it is negligible (velocity NEES 3.05 over 40 runs); on
``scaled(0.3)`` flights, whose roll-ins last 1.5 s, the velocity estimate is overconfident
(velocity NEES ~5.9; averaging consecutive IMU samples would give ~3.0). Position is unaffected
in both (position NEES ~3).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import groupby

import numpy as np

from shepf_ros.core import geodesy
from shepf_ros.core.frames import GRAVITY as G0
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample

STATE_NAMES = ("n", "e", "d", "vn", "ve", "vd", "bv_n", "bv_e", "bv_d", "ba_n", "ba_e", "ba_d", "b_h")
NX = len(STATE_NAMES)
P_, V_, BV, BA, BH = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), 12
VAGUE_VELOCITY_SIGMA = 10.0  # [m/s] prior std of v when no velocity sample shares the first fix's stamp


@dataclass(frozen=True)
class LimitResult:
    """Limit filter (and smoother) output on ``t`` (T,) [s], the flight's distinct sample stamps
    from the first one carrying a fix (after a velocity). ``x_*`` (T, 13), ``P_*`` (T, 13, 13)
    in the units and frame of the module docstring; the smoother's are None if not run."""

    t: np.ndarray
    x_filter: np.ndarray
    P_filter: np.ndarray
    x_smooth: np.ndarray | None = None
    P_smooth: np.ndarray | None = None

    def _pick(self, smoothed: bool) -> tuple[np.ndarray, np.ndarray]:
        if smoothed and self.x_smooth is None:
            raise ValueError("this result has no smoother output (run_limit(..., smoother=False))")
        return (self.x_smooth, self.P_smooth) if smoothed else (self.x_filter, self.P_filter)

    def position(self, smoothed: bool = False) -> np.ndarray:
        """Position (T, 3) n, e, d [m], datum NED."""
        return self._pick(smoothed)[0][:, P_]

    def position_cov(self, smoothed: bool = False) -> np.ndarray:
        """Position covariance (T, 3, 3) [m^2]."""
        return self._pick(smoothed)[1][:, P_, P_]

    def psi(self, smoothed: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Track azimuth ``atan2(v_e, v_n)`` (T,) [rad, 0..2 pi) in the datum axes, and its
        variance (T,) [rad^2] by first-order propagation of the velocity covariance."""
        x, P = self._pick(smoothed)
        vn, ve = x[:, 3], x[:, 4]
        J = np.column_stack([-ve, vn]) / (vn**2 + ve**2)[:, None]  # d psi / d(vn, ve), (T, 2)
        var = np.einsum("ti,tij,tj->t", J, P[:, 3:5, 3:5], J)
        return np.mod(np.arctan2(ve, vn), 2 * math.pi), var


def position_nees(result: LimitResult, x_true, smoothed: bool = False, mean: bool = True):
    """NEES of the 3 position states against ``x_true`` (T, >=3) [m] on ``result.t``: the mean
    over time (float) or, with ``mean=False``, the series (T,). Expected value 3."""
    x, P = result._pick(smoothed)
    err = np.asarray(x_true, dtype=float)[:, :3] - x[:, P_]
    nees = np.einsum("ti,ti->t", err, np.linalg.solve(P[:, P_, P_], err[..., None])[..., 0])
    return float(nees.mean()) if mean else nees


def kf_predict(x, P, F, Q, b=None):
    """Linear time update ``x' = F x + b``, ``P' = F P F^T + Q`` (n,), (n, n)."""
    x = F @ x if b is None else F @ x + b
    P = F @ P @ F.T + Q
    return x, 0.5 * (P + P.T)


def kf_update(x, P, innovation, H, R):
    """Measurement update with the innovation ``z - h(x)`` (m,), Jacobian ``H`` (m, n) and noise
    ``R`` (m, m); Joseph form. Returns ``(x, P, K)``, ``K`` (n, m) the gain."""
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (P, S symmetric)
    A = np.eye(x.size) - K @ H
    P = A @ P @ A.T + K @ R @ K.T
    return x + K @ innovation, 0.5 * (P + P.T), K


def rts_smooth(x_f, P_f, x_p, P_p, F, active=None):
    """Rauch-Tung-Striebel smoother. ``x_f`` (T, n), ``P_f`` (T, n, n) filtered; ``x_p``, ``P_p``
    the predictions at steps 1..T-1 (index 0 unused) and ``F`` (T, n, n) with ``F[k]`` the
    transition k-1 -> k. ``active`` (n,) bool: the states with variance (others are known and
    left as filtered). Returns ``(x_s, P_s)`` of the filtered shapes."""
    a = np.ones(x_f.shape[1], bool) if active is None else np.asarray(active, bool)
    x_s, P_s = x_f.copy(), P_f.copy()
    ia = np.ix_(a, a)
    for k in range(x_f.shape[0] - 2, -1, -1):
        Fa = F[k + 1][ia]
        C = np.linalg.solve(P_p[k + 1][ia], Fa @ P_f[k][ia]).T  # P_f F^T P_p^-1
        x_s[k, a] = x_f[k, a] + C @ (x_s[k + 1, a] - x_p[k + 1, a])
        Pk = P_f[k][ia] + C @ (P_s[k + 1][ia] - P_p[k + 1][ia]) @ C.T
        P_s[k][ia] = 0.5 * (Pk + Pk.T)
    return x_s, P_s


def default_accel_psd(cfg) -> float:
    """White-acceleration spectral density [m^2/s^3] for the no-IMU constant-velocity fallback:
    ``q = a_max^2 T`` with ``a_max`` the coordinated-turn acceleration at the larger planned speed
    and the bank-limited turn rate, ``T`` the velocity sample period (the common rule that
    ``sqrt(q T)`` be of the order of the largest velocity change over a sample period; Bar-Shalom,
    Li & Kirubarajan 2001, sec. 6.2.2). About 5.8 m^2/s^3 for the default flight at 1 Hz."""
    v_max = max(cfg.outbound_speed_mps, cfg.inbound_speed_mps)
    w = min(math.radians(cfg.turn_rate_deg_s), G0 * math.tan(math.radians(cfg.bank_limit_deg)) / v_max)
    return (v_max * w) ** 2 / cfg.velocity_rate_hz


def _rotation(lat, lon, datum) -> np.ndarray:
    """Rotation (3, 3) local NED at (lat, lon) [deg] -> datum NED."""
    return geodesy.rotate_local_ned_to_datum(np.eye(3), lat, lon, datum).T


def _process(cfg, dt, a, R, accel_psd):
    """Transition ``F`` (13, 13), input term ``b`` (13,) and noise ``Q`` (13, 13) over ``dt`` [s]
    with the held IMU sample ``a`` (3,) (local axes; None: constant velocity)."""
    F, b, Q = np.eye(NX), np.zeros(NX), np.zeros((NX, NX))
    F[P_, V_] = dt * np.eye(3)
    if a is None:
        q = accel_psd * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    else:
        F[P_, BA], F[V_, BA] = -0.5 * dt**2 * R, -dt * R
        b[P_], b[V_] = 0.5 * dt**2 * (R @ a), dt * (R @ a)
        q = cfg.imu_sigma_mps2**2 / cfg.imu_rate_hz * np.array([[dt**3 / 4, dt**2 / 2], [dt**2 / 2, dt]])
    Q[:6, :6] = np.kron(q, np.eye(3))
    return F, b, Q


def _prior(cfg, p0, R, v_meas, exact_v: bool, imu: bool):
    """Prior mean (13,) and covariance (13, 13) from the first fix (datum NED, ``p0``) and velocity
    sample (local axes); ``exact_v``: the velocity shares the fix's stamp (else a vague prior)."""
    x, P = np.zeros(NX), np.zeros((NX, NX))
    x[P_] = p0
    P[P_, P_] = R @ np.diag([cfg.fix_sigma_h_m**2, cfg.fix_sigma_h_m**2, cfg.fix_sigma_v_m**2]) @ R.T
    x[V_] = R @ v_meas  # v = R (z - b_v - noise)
    var_b = cfg.velocity_bias_sigma_mps**2
    P[BV, BV] = var_b * np.eye(3)
    if exact_v:
        P[V_, V_] = (cfg.velocity_sigma_mps**2 + var_b) * np.eye(3)
        P[V_, BV] = -var_b * R
        P[BV, V_] = -var_b * R.T
    else:
        P[V_, V_] = VAGUE_VELOCITY_SIGMA**2 * np.eye(3)
    if imu:
        P[BA, BA] = cfg.imu_bias_sigma_mps2**2 * np.eye(3)
    x[BH], P[BH, BH] = cfg.baro_bias_m, cfg.baro_bias_sigma_m**2
    return x, P


def _start(ticks, imu: bool):
    """Index of the first tick with a fix at or after the first velocity (and IMU) sample, and
    the latest velocity and IMU samples by then (the IMU one None without an IMU)."""
    vel = acc = None
    for i, (_, group) in enumerate(ticks):
        for s in group:
            if isinstance(s, VelocitySample):
                vel = s
            elif isinstance(s, ImuSample):
                acc = s
        if vel is not None and (acc is not None or not imu) and any(isinstance(s, FixSample) for s in group):
            return i, vel, acc
    raise ValueError("the flight has no fix after its first velocity (and IMU) sample")


def _update(cfg, s, x, P, R, p_lin, h_lin, datum):
    """Measurement update with the velocity, fix or altitude sample ``s``; ``R`` the rotation
    and ``p_lin`` (3,), ``h_lin`` the predicted position and its geodetic height [m]."""
    if isinstance(s, VelocitySample):
        H = np.zeros((3, NX))
        H[:, V_], H[:, BV] = R.T, np.eye(3)
        return kf_update(x, P, s.v_ned - H @ x, H, cfg.velocity_sigma_mps**2 * np.eye(3))[:2]
    if isinstance(s, FixSample):
        H = np.zeros((3, NX))
        H[:, P_] = np.eye(3)
        z = np.array(geodesy.geodetic_to_ned(s.lat_deg, s.lon_deg, s.alt_m, datum))
        cov = np.diag([cfg.fix_sigma_h_m**2, cfg.fix_sigma_h_m**2, cfg.fix_sigma_v_m**2])  # local N, E, up
        return kf_update(x, P, z - x[P_], H, R @ cov @ R.T)[:2]
    up = -R[:, 2]  # local up in datum axes = d h / d p
    H = np.zeros((1, NX))
    H[0, P_], H[0, BH] = up, 1.0
    h_pred = h_lin + up @ (x[P_] - p_lin) + x[BH]  # the EKF row, linearised at p_lin
    return kf_update(x, P, np.array([s.alt_m - h_pred]), H, np.array([[cfg.baro_sigma_m**2]]))[:2]


def run_limit(flight, smoother: bool = True, *, accel_psd: float | None = None) -> LimitResult:
    """Run the limit filter (and RTS smoother) over ``flight`` (a
    :class:`shepf_ros.sim.simulator.SimulatedFlight`, or any object with its ``config``,
    ``datum`` and ``samples()``); see the module docstring.

    The grid is every distinct sample stamp from the start (the first fix after a velocity
    sample). There the prior is the fix (its true noise) and the velocity sample of that stamp
    (true white noise plus bias; correlated with ``b_v``), biases ``N(0, sigma^2)`` and ``b_h ~
    N(baro_bias_m, baro_bias_sigma_m^2)``. ``accel_psd`` [m^2/s^3] is used only without an IMU
    (default :func:`default_accel_psd`).
    """
    cfg, datum = flight.config, flight.datum
    imu = cfg.imu_rate_hz > 0
    q_cv = default_accel_psd(cfg) if accel_psd is None else float(accel_psd)
    ticks = [(stamp, list(g)) for stamp, g in groupby(flight.samples(), key=lambda s: s.stamp)]
    i0, vel0, acc0 = _start(ticks, imu)
    exact_v = vel0.stamp == ticks[i0][0]
    a_hold = None if acc0 is None else acc0.a_ned

    ts, xs, Ps, xps, Pps, Fs = [], [], [], [], [], []
    for i in range(i0, len(ticks)):
        stamp, group = ticks[i]
        if i == i0:
            fix = next(s for s in group if isinstance(s, FixSample))
            p0 = np.array(geodesy.geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, datum))
            R = _rotation(fix.lat_deg, fix.lon_deg, datum)
            x, P = _prior(cfg, p0, R, vel0.v_ned, exact_v, imu)
            _, _, h_lin = geodesy.ned_to_geodetic(*p0, datum)
            p_lin, skip = p0, [fix, vel0]  # used by the prior (once each)
            xp, Pp, F = x, P, np.eye(NX)
        else:
            F, b, Q = _process(cfg, stamp - ts[-1], a_hold, R, q_cv)
            x, P = kf_predict(x, P, F, Q, b)
            xp, Pp, skip = x, P, []
            p_lin = x[P_].copy()
            lat, lon, h_lin = geodesy.ned_to_geodetic(*p_lin, datum)
            R = _rotation(lat, lon, datum)
        for s in group:
            used = next((j for j, q in enumerate(skip) if q is s), None)
            if used is not None:
                del skip[used]
            elif isinstance(s, ImuSample):
                a_hold = s.a_ned  # held over the next interval
            elif isinstance(s, VelocitySample | FixSample | AltitudeSample):
                x, P = _update(cfg, s, x, P, R, p_lin, h_lin, datum)
        ts.append(stamp)
        xs.append(x)
        Ps.append(P)
        xps.append(xp)
        Pps.append(Pp)
        Fs.append(F)

    t, x_f, P_f = np.array(ts), np.array(xs), np.array(Ps)
    if not smoother:
        return LimitResult(t, x_f, P_f)
    active = np.diagonal(P_f[0]) > 0
    x_s, P_s = rts_smooth(x_f, P_f, np.array(xps), np.array(Pps), np.array(Fs), active)
    return LimitResult(t, x_f, P_f, x_s, P_s)
