"""The base-turn simulator's configuration (:class:`SimConfig`) and its output, one flight's
truth and sensor samples (:class:`SimulatedFlight`); the scenario, frames and attitude are
described in :mod:`shepf_ros.sim.simulator`, the sensors in :mod:`shepf_ros.sim.sensors`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from shepf_ros.core import geodesy
from shepf_ros.core.frames import wrap_2pi
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, Sample, VelocitySample
from shepf_ros.sim.trajectory import ProfilePlan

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
    outbound_track_mag_deg: float = 107.0  # charted (the flown track is drawn, see sim/simulator.py)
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
    """One simulated flight. Truth arrays are on the grid ``t`` (K,), see :mod:`shepf_ros.sim.simulator`.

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
        to_ned = geodesy.projection_to_ned(projection)  # ValueError for an unknown name
        if projection == "tangent_plane":  # the frame the truth is flown in
            return self.x_true
        lat, lon, h = self.geodetic_true.T
        n, e, d = to_ned(lat, lon, h, self.datum)
        psi = wrap_2pi(np.arctan2(np.gradient(e, self.t), np.gradient(n, self.t)))
        return np.column_stack([n, e, d, psi])

    def mode_at(self, times) -> np.ndarray:
        """True mode (T,) at ``times`` [s]: the mode of the last truth step at or before each time."""
        idx = np.searchsorted(self.t, np.asarray(times, dtype=float) + 1e-9, side="right") - 1
        return self.mode_true[np.clip(idx, 0, self.t.size - 1)]
