"""Base-turn approach simulator: true state, true mode, and noisy sensor streams.

The scenario is the paper's (sec. 3.1, Fig. 3) instrument approach with a base turn at a
high-altitude aerodrome (elevation 3567.5 m, magnetic variation 0.3 deg W). The datum is
the VOR / IAF; its default position 29.3 N 90.9 E is **illustrative** (a plausible
high-plateau location), not a published fix. The flight (see :mod:`shepf_ros.sim.trajectory`):

1. outbound from the IAF at 7200 m MSL on the drawn WPT1 track (charted 107 deg magnetic =
   106.7 deg true; the paper's Table 1 gives the flown azimuth at WPT1 as N(108.127, 1.862)
   deg), constant speed and descent rate, down to the drawn WPT1 height (mode HH_DT);
2. a descending, bank-limited coordinated left turn to the drawn inbound azimuth at WPT2
   (charted 274 deg magnetic), about 150 m down, decelerating (mode TN_DT);
3. a constant-rate descent with a smooth level-off capture at ~5350 m MSL (mode HH_DT);
4. level flight towards the FAF (mode HH_CH).

Every run draws the switch heights and azimuths from the paper's Table 1 (heights above the
aerodrome): WPT1 ``H ~ N(2241.767, 3.046)``, ``eta ~ N(108.127, 1.862)`` deg; WPT2
``H ~ N(2086.072, 2.536)``, ``eta ~ N(274.845, 1.387)`` deg; level-off ``H ~ N(1786.758, 1.653)``.
The truth passes exactly through them at the switch steps. The default timing (switches near
399 s, 560 s, 628 s, total ~700 s) follows the paper's Fig. 4.

Frames. ``x_true`` is (n, e, d, psi) in the exact WGS-84 tangent plane (NED) at the datum and
``psi`` the grid track azimuth there. With ``earth="curved"`` (default, physical) the vertical
profile is flown in *altitude*: level flight keeps the height above the ellipsoid constant, so
the tangent-plane ``d`` of a level aircraft 40 km out is ~120 m larger than ``-H`` (the
plane rises above the curved earth). With
``earth="flat"`` the profile is flown in the tangent plane itself (``d = -H``). Heights are
ellipsoidal and equal to MSL (zero geoid undulation, a simulator simplification). Sensor
vectors (velocity, acceleration) are in the aircraft's *local* NED axes, obtained from the
datum-axis truth with the exact rotation of :func:`shepf_ros.core.geodesy.rotate_local_ned_to_datum`.

Sensors (each on its own rate grid from t = 0, optional Gaussian stamp jitter):

* GNSS fix: true lat/lon/h plus white noise of std ``fix_sigma_h_m`` north/east and
  ``fix_sigma_v_m`` up [m]; NavSatFix-style diagonal ENU covariance (REP 145) with those values;
* barometric altitude: true altitude + a per-run bias + white noise ``baro_sigma_m``; the bias is
  ``baro_bias_m`` plus, when ``baro_bias_sigma_m > 0``, a per-run draw ``N(0, baro_bias_sigma_m)``;
* velocity: true local-NED ground velocity + a per-run constant bias (each axis drawn
  ``N(0, velocity_bias_sigma_mps)``) + white noise ``velocity_sigma_mps``;
* IMU: true local-NED kinematic acceleration (gravity removed) + per-run bias
  (``N(0, imu_bias_sigma_mps2)``) + white noise ``imu_sigma_mps2``; ``imu_rate_hz = 0`` means no IMU.

Reception gaps (``gap_every_s`` not None): outages of the receiver that delivers the fixes,
velocities and baro altitudes (one source, as ADS-B messages seen from the ground; the IMU, if
any, is on board and unaffected). From t = 0 the time to the next gap start is drawn uniformly
from ``gap_every_s`` and each gap's duration from ``gap_duration_s``; no fix, velocity or
altitude is recorded with a stamp in a closed gap [t0, t1]. The noise is drawn for every
stamp before the gaps are cut out, so a flight with gaps is the same flight without them minus
the dropped samples. :meth:`SimConfig.surveillance` gives that regime's configuration.

Attitude (roll, pitch, yaw of body FRD w.r.t. local NED): yaw along the air-relative velocity,
pitch equal to the air-relative flight-path angle (zero angle of attack), roll the coordinated
bank ``atan(V_air w / g)`` of the ground-track turn rate ``w`` (an approximation with wind).
Wind (constant, horizontal, local NED) only changes the attitude: the ground track is planned.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from shepf_ros.core import geodesy
from shepf_ros.core.frames import GRAVITY, wrap_2pi
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    AltitudeSample,
    FixSample,
    ImuSample,
    Sample,
    VelocitySample,
)
from shepf_ros.sim.trajectory import ProfilePlan, kinematics, plan_profile

MODE_NAMES = ("HH_CH", "TN_CH", "HH_DT", "TN_DT")  # model-file order (config/base_turn.yaml)

# Paper Table 1: (mean, std) of the switch heights [m above the aerodrome] and azimuths [deg].
TABLE1 = {
    "wpt1_height": (2241.767, 3.046),
    "wpt1_azimuth": (108.127, 1.862),
    "wpt2_height": (2086.072, 2.536),
    "wpt2_azimuth": (274.845, 1.387),
    "level_height": (1786.758, 1.653),
}


@dataclass(frozen=True)
class SimConfig:
    """Simulator configuration. Units: s, Hz, m, m/s, m/s^2, deg, deg/s.

    ``switch_stats`` maps the Table-1 keys to (mean, std); ``randomize_switches=False`` flies
    the means. ``duration_scale`` (see :meth:`scaled`) is recorded for provenance only.
    """

    dt: float = 0.1
    datum_lat_deg: float = 29.3  # illustrative VOR / IAF position
    datum_lon_deg: float = 90.9
    aerodrome_elevation_m: float = 3567.5  # datum height h0 [m MSL]
    magnetic_variation_deg: float = -0.3  # east positive: true = magnetic + variation
    iaf_altitude_m: float = 7200.0  # [m MSL]
    outbound_track_mag_deg: float = 107.0  # charted (the flown track is drawn, see the module doc)
    inbound_track_mag_deg: float = 274.0
    switch_stats: dict = field(default_factory=lambda: dict(TABLE1))
    randomize_switches: bool = True
    outbound_speed_mps: float = 115.0  # ground speed IAF -> WPT1
    inbound_speed_mps: float = 100.0  # ground speed after the turn
    outbound_descent_rate_mps: float = 3.5
    final_descent_rate_mps: float = 4.4
    turn_rate_deg_s: float = 1.2  # demanded; limited by the bank limit
    bank_limit_deg: float = 25.0
    turn_direction: str = "left"
    roll_time_s: float = 5.0  # roll-in / roll-out ramp of the turn rate
    pitch_time_s: float = 8.0  # descent-rate transitions at both ends of the turn
    capture_time_s: float = 10.0  # level-off capture (descent rate -> 0)
    level_duration_s: float = 72.0
    earth: str = "curved"  # "curved" (fly altitude) or "flat" (fly the tangent plane)
    wind_ne_mps: tuple[float, float] = (0.0, 0.0)  # constant wind towards (north, east) [m/s]
    fix_rate_hz: float = 1.0
    baro_rate_hz: float = 5.0
    velocity_rate_hz: float = 10.0
    imu_rate_hz: float = 10.0
    stamp_jitter_s: float = 0.0  # std of Gaussian stamp jitter (clipped to 0.4 period)
    fix_sigma_h_m: float = 3.0
    fix_sigma_v_m: float = 5.0
    baro_sigma_m: float = 2.0
    baro_bias_m: float = 0.0
    baro_bias_sigma_m: float = 0.0  # per-run baro bias ~ baro_bias_m + N(0, this) when > 0
    velocity_sigma_mps: float = 0.1
    velocity_bias_sigma_mps: float = 0.05
    imu_sigma_mps2: float = 0.05
    imu_bias_sigma_mps2: float = 0.01
    gap_every_s: tuple[float, float] | None = None  # uniform range of the time between gaps [s]
    gap_duration_s: tuple[float, float] = (5.0, 20.0)  # uniform range of a gap's duration [s]
    duration_scale: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"SimConfig.{f.name} must be finite, got {value!r}")
        positive = ("dt", "fix_rate_hz", "baro_rate_hz", "velocity_rate_hz")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"SimConfig.{name} must be positive, got {getattr(self, name)!r}")
        nonneg = ("imu_rate_hz", "stamp_jitter_s", "fix_sigma_h_m", "fix_sigma_v_m", "baro_sigma_m",
                  "baro_bias_sigma_m", "velocity_sigma_mps", "velocity_bias_sigma_mps", "imu_sigma_mps2",
                  "imu_bias_sigma_mps2")
        for name in nonneg:
            if getattr(self, name) < 0:
                raise ValueError(f"SimConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.earth not in ("curved", "flat"):
            raise ValueError(f"SimConfig.earth must be 'curved' or 'flat', got {self.earth!r}")
        missing = set(TABLE1) - set(self.switch_stats)
        if missing:
            raise ValueError(f"SimConfig.switch_stats lacks {sorted(missing)}")
        for name in ("gap_every_s", "gap_duration_s"):
            value = getattr(self, name)
            if value is None and name == "gap_every_s":
                continue
            ok = isinstance(value, tuple) and len(value) == 2 and all(map(math.isfinite, value))
            if not ok or not 0 < value[0] <= value[1]:
                raise ValueError(f"SimConfig.{name} must be (low, high) with 0 < low <= high, got {value!r}")

    @classmethod
    def surveillance(cls, **overrides) -> SimConfig:
        """The ``surveillance`` regime: the aircraft as a ground receiver sees it over ADS-B.

        Fixes 1 Hz, 10 m noise horizontal and vertical; ground velocity from the same messages,
        1 Hz, 0.5 m/s noise (the default per-run velocity bias kept); barometric altitude 1 Hz
        with a 60 m bias and 8 m noise (ADS-B reports pressure altitude in 25 ft = 7.6 m steps,
        and pressure and geometric height differ by weather: 8 m lumps both); no IMU;
        reception gaps every 20-60 s lasting 5-20 s, dropping all three. The switch draws and
        the flight are the default ones. ``overrides`` replace any field.
        """
        values = dict(
            fix_rate_hz=1.0, fix_sigma_h_m=10.0, fix_sigma_v_m=10.0,
            velocity_rate_hz=1.0, velocity_sigma_mps=0.5,
            baro_rate_hz=1.0, baro_bias_m=60.0, baro_sigma_m=8.0,
            imu_rate_hz=0.0, gap_every_s=(20.0, 60.0), gap_duration_s=(5.0, 20.0),
        )
        values.update(overrides)
        return cls(**values)

    def scaled(self, factor: float) -> SimConfig:
        """A shorter (factor < 1) flight for tests and previews, not the paper's flight.

        Durations scale by ``factor``: speeds x factor, descent and turn rates / factor (so the
        bank angle is unchanged), level duration x factor; the ramps of the turn and the
        level-off x factor. Heights, azimuths and sensors are unchanged.
        """
        if not 0 < factor <= 1:
            raise ValueError(f"duration scale must be in (0, 1], got {factor!r}")
        return replace(
            self,
            outbound_speed_mps=self.outbound_speed_mps * factor,
            inbound_speed_mps=self.inbound_speed_mps * factor,
            outbound_descent_rate_mps=self.outbound_descent_rate_mps / factor,
            final_descent_rate_mps=self.final_descent_rate_mps / factor,
            turn_rate_deg_s=self.turn_rate_deg_s / factor,
            roll_time_s=max(self.roll_time_s * factor, 2 * self.dt),
            pitch_time_s=max(self.pitch_time_s * factor, 2 * self.dt),
            capture_time_s=max(self.capture_time_s * factor, 2 * self.dt),
            level_duration_s=self.level_duration_s * factor,
            duration_scale=self.duration_scale * factor,
        )

    @property
    def charted_tracks_true_deg(self) -> tuple[float, float]:
        """The procedure's outbound and inbound tracks [deg true]: magnetic + variation."""
        return (self.outbound_track_mag_deg + self.magnetic_variation_deg,
                self.inbound_track_mag_deg + self.magnetic_variation_deg)

    @property
    def datum(self) -> geodesy.Datum:
        return geodesy.Datum(self.datum_lat_deg, self.datum_lon_deg, self.aerodrome_elevation_m)


@dataclass
class SimulatedFlight:
    """One simulated flight. Truth arrays are on the grid ``t`` (K,), see the module docstring.

    ``geodetic_true`` (K, 3) lat, lon [deg], h [m]; ``v_true_local`` / ``a_true_local`` (K, 3)
    the true velocity / acceleration in the aircraft's local NED axes; ``switch_times`` (3,)
    [s] of m3->m4, m4->m3, m3->m1; ``waypoints`` name -> dict of ``t`` [s], ``n``, ``e``, ``d``
    [m], ``height_m`` (above the aerodrome) and ``psi_deg`` at IAF, WPT1, WPT2, LEVEL (level-off)
    and FAF (end of the run); ``gaps`` the reception gaps (t0, t1) [s] (closed; empty without).
    """

    config: SimConfig
    seed: int
    datum: geodesy.Datum
    plan: ProfilePlan
    t: np.ndarray
    x_true: np.ndarray
    v_true_ned: np.ndarray
    a_true_ned: np.ndarray
    v_true_local: np.ndarray
    a_true_local: np.ndarray
    geodetic_true: np.ndarray
    attitude_rpy: np.ndarray
    mode_true: np.ndarray
    fixes: list[FixSample]
    altitudes: list[AltitudeSample]
    velocities: list[VelocitySample]
    imu: list[ImuSample]
    true_noise: dict
    switch_times: np.ndarray
    waypoints: dict
    mode_names: tuple[str, ...] = MODE_NAMES
    gaps: list[tuple[float, float]] = field(default_factory=list)

    def samples(self) -> list[Sample]:
        """All samples merged and sorted by stamp; at equal stamps inputs (velocity, IMU) come
        before measurements (altitude, fix)."""
        order = {VelocitySample: 0, ImuSample: 1, AltitudeSample: 2, FixSample: 3}
        merged = [*self.velocities, *self.imu, *self.altitudes, *self.fixes]
        return sorted(merged, key=lambda s: (s.stamp, order[type(s)]))

    def truth_at(self, times, projection: str = "tangent_plane") -> np.ndarray:
        """True state (T, 4) at ``times`` (T,) [s], linear interpolation (psi unwrapped first).

        ``projection="great_circle"`` gives the state in the paper's spherical convention
        (:func:`shepf_ros.core.geodesy.great_circle_geodetic_to_ned`, ``d = h0 - h``, psi the
        track azimuth of that map), the frame of a model file using that projection.
        """
        x = self.x_in(projection)
        times = np.asarray(times, dtype=float)
        out = np.empty((times.size, 4))
        psi = np.unwrap(x[:, 3])
        for i, col in enumerate((x[:, 0], x[:, 1], x[:, 2], psi)):
            out[:, i] = np.interp(times, self.t, col)
        out[:, 3] = wrap_2pi(out[:, 3])
        return out

    def x_in(self, projection: str) -> np.ndarray:
        """The true state (K, 4) in the NED convention of ``projection`` (see :meth:`truth_at`)."""
        if projection == "tangent_plane":
            return self.x_true
        if projection != "great_circle":
            raise ValueError(f"unknown projection {projection!r}")
        lat, lon, h = self.geodetic_true.T
        n, e, d = geodesy.great_circle_geodetic_to_ned(lat, lon, h, self.datum)
        psi = wrap_2pi(np.arctan2(np.gradient(e, self.t), np.gradient(n, self.t)))
        return np.column_stack([n, e, d, psi])

    def mode_at(self, times) -> np.ndarray:
        """True mode (T,) at ``times`` [s]: the mode of the last truth step at or before each time."""
        idx = np.searchsorted(self.t, np.asarray(times, dtype=float) + 1e-9, side="right") - 1
        return self.mode_true[np.clip(idx, 0, self.t.size - 1)]


def _draw_switches(cfg: SimConfig, rng: np.random.Generator) -> dict:
    stats = cfg.switch_stats
    if not cfg.randomize_switches:
        return {k: float(stats[k][0]) for k in TABLE1}
    return {k: float(rng.normal(stats[k][0], stats[k][1])) for k in TABLE1}


def _curved_down(n, e, target_h, datum, iterations: int = 4):
    """Tangent-plane d (K,) such that the point (n, e, d) has ellipsoidal height ``target_h``."""
    d = datum.h_m - target_h  # flat first guess
    for _ in range(iterations):
        _, _, h = geodesy.ned_to_geodetic(n, e, d, datum)
        d = d - (target_h - h)  # dh/dd ~= -1 near the datum
    return d


def _local_axes(lat, lon, datum) -> np.ndarray:
    """Rotation (K, 3, 3) from the local NED axes at each point to the datum's NED axes."""
    cols = [geodesy.rotate_local_ned_to_datum(np.eye(3)[i], lat, lon, datum) for i in range(3)]
    return np.stack(cols, axis=-1)


def _stamps(rate_hz: float, t_end: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    period = 1.0 / rate_hz
    base = np.arange(math.floor(t_end / period + 1e-9) + 1) * period  # (S,)
    if jitter > 0:
        base = base + np.clip(rng.normal(0.0, jitter, base.size), -0.4 * period, 0.4 * period)
        base = np.sort(np.clip(base, 0.0, t_end))
    return base


def _draw_gaps(cfg: SimConfig, t_end: float, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Reception gaps (t0, t1) [s] starting before ``t_end`` (see the module docstring)."""
    gaps: list[tuple[float, float]] = []
    if cfg.gap_every_s is None:
        return gaps
    t = 0.0
    while (t0 := t + rng.uniform(*cfg.gap_every_s)) < t_end:
        t = t0 + rng.uniform(*cfg.gap_duration_s)
        gaps.append((float(t0), float(t)))
    return gaps


def _outside(stamps: np.ndarray, gaps) -> np.ndarray:
    """Mask (S,) of the stamps lying in no closed gap."""
    keep = np.ones(stamps.size, dtype=bool)
    for t0, t1 in gaps:
        keep &= (stamps < t0) | (stamps > t1)
    return keep


def _interp(times, t, values) -> np.ndarray:
    """Linear interpolation of the columns of ``values`` (K, C) at ``times`` (S,) -> (S, C)."""
    return np.column_stack([np.interp(times, t, values[:, i]) for i in range(values.shape[1])])


def simulate_flight(config: SimConfig | None = None, seed: int = 0) -> SimulatedFlight:
    """Simulate one base-turn approach; the same (config, seed) gives the same flight.

    Independent random streams (numpy SeedSequence children) are used for the switch draws,
    the sensor biases, each sensor's noise, the stamp jitter and the reception gaps, so that
    changing e.g. a sensor rate does not change the trajectory. (The gap stream is the eighth
    child: adding it left the first seven, and so every flight without gaps, unchanged.)
    """
    cfg = config or SimConfig()
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(8)]
    rng_switch, rng_bias, rng_fix, rng_baro, rng_vel, rng_imu, rng_jit, rng_gap = streams
    datum = cfg.datum
    sw = _draw_switches(cfg, rng_switch)
    plan = plan_profile(
        dt=cfg.dt, h0_above=cfg.iaf_altitude_m - cfg.aerodrome_elevation_m,
        h1=sw["wpt1_height"], eta1_deg=sw["wpt1_azimuth"], h2=sw["wpt2_height"],
        eta2_deg=sw["wpt2_azimuth"], h3=sw["level_height"], v1=cfg.outbound_speed_mps,
        v2=cfg.inbound_speed_mps, outbound_rate=cfg.outbound_descent_rate_mps,
        final_rate=cfg.final_descent_rate_mps, turn_rate_deg_s=cfg.turn_rate_deg_s,
        bank_limit_deg=cfg.bank_limit_deg, turn_direction=cfg.turn_direction,
        roll_s=cfg.roll_time_s, pitch_s=cfg.pitch_time_s, capture_s=cfg.capture_time_s,
        level_s=cfg.level_duration_s,
    )
    kin = kinematics(plan, cfg.dt)
    t = kin.t  # (K,)
    cos_p, sin_p = np.cos(kin.psi), np.sin(kin.psi)
    if cfg.earth == "curved":
        d = _curved_down(kin.n, kin.e, datum.h_m + kin.H, datum)
    else:
        d = -kin.H
    corr = d + kin.H  # curvature correction of d [m] (0 for a flat earth)
    corr_dot = np.gradient(corr, t, edge_order=2)
    corr_ddot = np.gradient(corr_dot, t, edge_order=2)
    x_true = np.column_stack([kin.n, kin.e, d, wrap_2pi(kin.psi)])  # (K, 4)
    v_ned = np.column_stack([kin.V * cos_p, kin.V * sin_p, -kin.H_dot + corr_dot])  # (K, 3)
    a_ned = np.column_stack([
        kin.V_dot * cos_p - kin.V * kin.w * sin_p,
        kin.V_dot * sin_p + kin.V * kin.w * cos_p,
        -kin.H_ddot + corr_ddot,
    ])
    lat, lon, h = geodesy.ned_to_geodetic(kin.n, kin.e, d, datum)
    geodetic_true = np.column_stack([lat, lon, h])
    rot = _local_axes(lat, lon, datum)  # (K, 3, 3) local -> datum
    v_loc = np.einsum("kji,kj->ki", rot, v_ned)  # rot^T v
    a_loc = np.einsum("kji,kj->ki", rot, a_ned)

    v_air = v_loc - np.array([cfg.wind_ne_mps[0], cfg.wind_ne_mps[1], 0.0])
    v_air_h = np.hypot(v_air[:, 0], v_air[:, 1])
    attitude = np.column_stack([
        np.arctan(v_air_h * kin.w / GRAVITY),
        np.arctan2(-v_air[:, 2], v_air_h),
        wrap_2pi(np.arctan2(v_air[:, 1], v_air[:, 0])),
    ])

    t_end = float(t[-1])
    jit = cfg.stamp_jitter_s
    vel_bias = rng_bias.normal(0.0, cfg.velocity_bias_sigma_mps, 3)
    imu_bias = rng_bias.normal(0.0, cfg.imu_bias_sigma_mps2, 3)
    baro_bias = cfg.baro_bias_m
    if cfg.baro_bias_sigma_m > 0:  # the stream's 7th draw, only then (flights without it unchanged)
        baro_bias += float(rng_bias.normal(0.0, cfg.baro_bias_sigma_m))
    gaps = _draw_gaps(cfg, t_end, rng_gap)

    ts = _stamps(cfg.fix_rate_hz, t_end, jit, rng_jit)
    geo = _interp(ts, t, geodetic_true)
    noise = rng_fix.normal(0.0, 1.0, (ts.size, 3)) * [cfg.fix_sigma_h_m, cfg.fix_sigma_h_m, cfg.fix_sigma_v_m]
    keep = _outside(ts, gaps)
    dlat, dlon = geodesy.metres_to_geodetic_residual(noise[:, 0], noise[:, 1], geo[:, 0], geo[:, 2])
    cov_enu = np.diag([cfg.fix_sigma_h_m**2, cfg.fix_sigma_h_m**2, cfg.fix_sigma_v_m**2])
    fixes = [
        FixSample(float(s), float(la), float(lo), float(hh), covariance_enu=cov_enu.copy(),
                  covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN)
        for s, la, lo, hh in zip(ts, geo[:, 0] + dlat, geodesy.wrap_lon_deg(geo[:, 1] + dlon),
                                 geo[:, 2] + noise[:, 2], strict=True)
    ]
    fixes = [s for s, k in zip(fixes, keep, strict=True) if k]

    ts = _stamps(cfg.baro_rate_hz, t_end, jit, rng_jit)
    alt = np.interp(ts, t, h) + baro_bias + rng_baro.normal(0.0, cfg.baro_sigma_m, ts.size)
    var = cfg.baro_sigma_m**2
    keep = _outside(ts, gaps)
    altitudes = [AltitudeSample(float(s), float(a), var) for s, a in zip(ts[keep], alt[keep], strict=True)]

    ts = _stamps(cfg.velocity_rate_hz, t_end, jit, rng_jit)
    vel = _interp(ts, t, v_loc) + vel_bias + rng_vel.normal(0.0, cfg.velocity_sigma_mps, (ts.size, 3))
    keep = _outside(ts, gaps)
    velocities = [VelocitySample(float(s), v) for s, v in zip(ts[keep], vel[keep], strict=True)]

    imu = []
    if cfg.imu_rate_hz > 0:
        ts = _stamps(cfg.imu_rate_hz, t_end, jit, rng_jit)
        acc = _interp(ts, t, a_loc) + imu_bias + rng_imu.normal(0.0, cfg.imu_sigma_mps2, (ts.size, 3))
        imu = [ImuSample(float(s), a) for s, a in zip(ts, acc, strict=True)]

    true_noise = {
        "fix_sigma_h_m": cfg.fix_sigma_h_m,
        "fix_sigma_v_m": cfg.fix_sigma_v_m,
        "baro_sigma_m": cfg.baro_sigma_m,
        "baro_bias_m": baro_bias,
        "baro_bias_sigma_m": cfg.baro_bias_sigma_m,
        "velocity_sigma_mps": cfg.velocity_sigma_mps,
        "velocity_bias_mps": vel_bias.tolist(),
        "velocity_bias_sigma_mps": cfg.velocity_bias_sigma_mps,
        "imu_sigma_mps2": cfg.imu_sigma_mps2,
        "imu_bias_mps2": imu_bias.tolist(),
        "imu_bias_sigma_mps2": cfg.imu_bias_sigma_mps2,
        "stamp_jitter_s": jit,
        "gaps_s": [list(g) for g in gaps],
    }
    switch_times = np.array(plan.switch_times)
    idx = {"IAF": 0, "WPT1": 0, "WPT2": 0, "LEVEL": 0, "FAF": t.size - 1}
    for name, ts_ in zip(("WPT1", "WPT2", "LEVEL"), switch_times, strict=True):
        idx[name] = round(ts_ / cfg.dt)
    waypoints = {
        name: {"t": float(t[i]), "n": float(x_true[i, 0]), "e": float(x_true[i, 1]), "d": float(x_true[i, 2]),
               "height_m": float(h[i] - datum.h_m), "psi_deg": math.degrees(x_true[i, 3])}
        for name, i in idx.items()
    }
    return SimulatedFlight(
        config=cfg, seed=int(seed), datum=datum, plan=plan, t=t, x_true=x_true, v_true_ned=v_ned,
        a_true_ned=a_ned, v_true_local=v_loc, a_true_local=a_loc, geodetic_true=geodetic_true,
        attitude_rpy=attitude, mode_true=kin.mode, fixes=fixes, altitudes=altitudes,
        velocities=velocities, imu=imu, true_noise=true_noise, switch_times=switch_times,
        waypoints=waypoints, gaps=gaps,
    )
