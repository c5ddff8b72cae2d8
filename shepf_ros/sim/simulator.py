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

Sensors (rates, noise, biases, reception gaps): :mod:`shepf_ros.sim.sensors`. The
configuration and the flight record: :mod:`shepf_ros.sim.flight`.

Attitude (roll, pitch, yaw of body FRD w.r.t. local NED): yaw along the air-relative velocity,
pitch equal to the air-relative flight-path angle (zero angle of attack), roll the coordinated
bank ``atan(V_air w / g)`` of the ground-track turn rate ``w`` (an approximation with wind).
Wind (constant, horizontal, local NED) only changes the attitude: the ground track is planned.
"""
from __future__ import annotations

import math

import numpy as np

from shepf_ros.core import geodesy
from shepf_ros.core.frames import GRAVITY, wrap_2pi
from shepf_ros.sim.flight import TABLE1, SimConfig, SimulatedFlight
from shepf_ros.sim.sensors import simulate_sensors
from shepf_ros.sim.trajectory import kinematics, plan_profile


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
    rng_switch, *rng_sensors = streams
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

    sensors = simulate_sensors(cfg, t, geodetic_true, v_loc, a_loc, rng_sensors)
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
        attitude_rpy=attitude, mode_true=kin.mode, fixes=sensors.fixes, altitudes=sensors.altitudes,
        velocities=sensors.velocities, imu=sensors.imu, true_noise=sensors.true_noise,
        switch_times=switch_times, waypoints=waypoints, gaps=sensors.gaps,
    )
