"""Tests of the base-turn simulator: geometry, mode sequence, Table-1 switches, kinematic
consistency, frames (pymap3d as the independent geodesy oracle), sensor rates and noise."""
import math

import numpy as np
import pymap3d
import pytest

from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample
from shepf_ros.sim.simulator import TABLE1, SimConfig, simulate_flight

H0 = 3567.5  # aerodrome elevation [m]
HH_CH, TN_CH, HH_DT, TN_DT = 0, 1, 2, 3


@pytest.fixture(scope="module")
def flight():
    return simulate_flight(seed=7)


def height_above_aerodrome(f):
    return f.geodetic_true[:, 2] - H0


def switch_indices(f):
    return np.flatnonzero(np.diff(f.mode_true) != 0) + 1


def test_mode_sequence_and_timing(flight):
    idx = switch_indices(flight)
    assert flight.mode_true[0] == HH_DT
    assert [int(flight.mode_true[i]) for i in idx] == [TN_DT, HH_DT, HH_CH]
    assert flight.mode_names == ("HH_CH", "TN_CH", "HH_DT", "TN_DT")
    # the paper's Fig. 4 timing: switches near 399 s, 560 s, 628 s, about 700 s in all
    for t_switch, target in zip(flight.t[idx], (399.0, 560.0, 628.0), strict=True):
        assert abs(t_switch - target) < 15.0
    assert 650.0 < flight.t[-1] < 760.0
    assert np.allclose(np.diff(flight.t), 0.1) and flight.t[0] == 0.0


def test_procedure_geometry(flight):
    """IAF at the datum and 7200 m MSL, ~1400 m outbound descent, ~150 m in a left turn,
    level at ~5350 m MSL; tracks constant on the straight legs."""
    H = height_above_aerodrome(flight)
    i1, i2, i3 = switch_indices(flight)
    n, e, psi = flight.x_true[:, 0], flight.x_true[:, 1], flight.x_true[:, 3]
    assert (n[0], e[0]) == (0.0, 0.0)
    assert flight.geodetic_true[0, 2] == pytest.approx(7200.0, abs=1e-6)
    assert flight.geodetic_true[0, :2] == pytest.approx([29.3, 90.9], abs=1e-9)
    assert 1370 < H[0] - H[i1] < 1420
    assert 140 < H[i1] - H[i2] < 170
    assert H[i3] + H0 == pytest.approx(5350.0, abs=10.0)
    assert np.ptp(H[i3:]) < 1e-6  # level flight keeps its altitude (curved earth)
    # outbound: straight from the IAF, WPT1 on the outbound radial
    assert np.ptp(psi[:i1]) < 1e-12
    assert math.degrees(math.atan2(e[i1], n[i1])) % 360 == pytest.approx(math.degrees(psi[0]), abs=1e-6)
    # turn: monotonic left turn from eta1 to eta2
    turn = np.unwrap(psi[i1:i2 + 1])
    assert np.all(np.diff(turn) <= 1e-12)
    left_turn = math.radians((math.degrees(psi[i1]) - math.degrees(psi[i2])) % 360)
    assert turn[0] - turn[-1] == pytest.approx(left_turn)
    assert np.ptp(psi[i2:]) < 1e-12
    # the flown tracks lie near the charted 107 / 274 deg magnetic (0.3 deg W: 106.7 / 273.7 true)
    out_true, in_true = flight.config.charted_tracks_true_deg
    assert (out_true, in_true) == pytest.approx((106.7, 273.7))
    assert abs(math.degrees(psi[0]) - out_true) < 6.0 and abs(math.degrees(psi[-1]) - in_true) < 6.0
    # bank-limited coordinated turn, realistic speeds and ~1 deg/s
    bank = np.degrees(np.abs(flight.attitude_rpy[:, 0]))
    assert 5.0 < bank.max() <= 25.0
    speed = np.hypot(flight.v_true_ned[:, 0], flight.v_true_ned[:, 1])
    assert 95.0 < speed.min() and speed.max() < 135.0
    rate = np.degrees(np.abs(np.diff(turn))).max() / 0.1
    assert 0.8 < rate < 2.0
    # the roll sign: a left turn banks left (negative roll)
    assert flight.attitude_rpy[(i1 + i2) // 2, 0] < 0


def test_switch_values_follow_table1():
    """Over many seeded flights the truth at the switch steps has Table 1's statistics."""
    rows = []
    for seed in range(120):
        f = simulate_flight(seed=seed)
        H = height_above_aerodrome(f)
        i1, i2, i3 = switch_indices(f)
        rows.append([H[i1], math.degrees(f.x_true[i1, 3]), H[i2], math.degrees(f.x_true[i2, 3]), H[i3]])
    rows = np.array(rows)
    for col, key in enumerate(("wpt1_height", "wpt1_azimuth", "wpt2_height", "wpt2_azimuth", "level_height")):
        mean, std = TABLE1[key]
        assert abs(rows[:, col].mean() - mean) < 4 * std / math.sqrt(len(rows)), key
        assert rows[:, col].std(ddof=1) == pytest.approx(std, rel=0.3), key


def test_means_flown_without_randomisation():
    f = simulate_flight(SimConfig(randomize_switches=False), seed=3)
    H = height_above_aerodrome(f)
    i1, i2, i3 = switch_indices(f)
    assert H[i1] == pytest.approx(TABLE1["wpt1_height"][0], abs=1e-6)
    assert math.degrees(f.x_true[i1, 3]) == pytest.approx(TABLE1["wpt1_azimuth"][0], abs=1e-9)
    assert H[i2] == pytest.approx(TABLE1["wpt2_height"][0], abs=1e-6)
    assert math.degrees(f.x_true[i2, 3]) == pytest.approx(TABLE1["wpt2_azimuth"][0], abs=1e-6)
    assert H[i3] == pytest.approx(TABLE1["level_height"][0], abs=1e-6)


def test_kinematics_consistent_by_finite_differences(flight):
    dt = 0.1
    v_num = np.gradient(flight.x_true[:, :3], dt, axis=0)[1:-1]
    assert np.abs(v_num - flight.v_true_ned[1:-1]).max() < 2e-3  # m/s
    a_num = np.gradient(flight.v_true_ned, dt, axis=0)[1:-1]
    assert np.abs(a_num - flight.a_true_ned[1:-1]).max() < 2e-2  # m/s^2, kinks of the roll ramps
    psi_track = np.arctan2(flight.v_true_ned[:, 1], flight.v_true_ned[:, 0]) % (2 * math.pi)
    assert np.abs(np.angle(np.exp(1j * (psi_track - flight.x_true[:, 3])))).max() < 1e-9


def test_frames_against_pymap3d(flight):
    k = slice(None, None, 97)
    lat, lon, h = pymap3d.ned2geodetic(*flight.x_true[k, :3].T, 29.3, 90.9, H0)
    assert np.allclose(lat, flight.geodetic_true[k, 0], atol=1e-9)
    assert np.allclose(lon, flight.geodetic_true[k, 1], atol=1e-9)
    assert np.allclose(h, flight.geodetic_true[k, 2], atol=1e-4)
    # local NED velocity: datum NED -> ECEF -> local ENU at the aircraft
    vn, ve, vd = flight.v_true_ned[k].T
    u, v, w = pymap3d.enu2uvw(ve, vn, -vd, 29.3, 90.9)
    e2, n2, up2 = pymap3d.uvw2enu(u, v, w, flight.geodetic_true[k, 0], flight.geodetic_true[k, 1])
    assert np.allclose(np.column_stack([n2, e2, -up2]), flight.v_true_local[k], atol=1e-9)
    # level flight over the curved earth: no local vertical speed, but d drifts in the datum frame
    i3 = switch_indices(flight)[2]
    assert np.abs(flight.v_true_local[i3 + 1:, 2]).max() < 1e-6
    assert np.abs(flight.v_true_ned[i3 + 1:, 2]).min() > 0.1


def test_flat_earth_flies_the_tangent_plane():
    f = simulate_flight(SimConfig(earth="flat"), seed=7)
    i3 = switch_indices(f)[2]
    assert np.ptp(f.x_true[i3:, 2]) < 1e-9
    assert f.x_true[i3, 2] == pytest.approx(-f.plan.h3)


def test_sensor_rates_and_stamps(flight):
    t_end = flight.t[-1]
    for samples, rate in ((flight.fixes, 1.0), (flight.altitudes, 5.0), (flight.velocities, 10.0),
                          (flight.imu, 10.0)):
        stamps = np.array([s.stamp for s in samples])
        assert len(stamps) == math.floor(t_end * rate + 1e-9) + 1
        assert np.allclose(np.diff(stamps), 1.0 / rate)
    merged = flight.samples()
    assert len(merged) == sum(map(len, (flight.fixes, flight.altitudes, flight.velocities, flight.imu)))
    assert all(a.stamp <= b.stamp for a, b in zip(merged, merged[1:], strict=False))
    assert isinstance(merged[0], VelocitySample | ImuSample)  # inputs first at equal stamps


def test_configurable_rates_and_jitter():
    cfg = SimConfig(fix_rate_hz=2.0, baro_rate_hz=4.0, stamp_jitter_s=0.01).scaled(0.3)
    f = simulate_flight(cfg, seed=2)
    stamps = np.array([s.stamp for s in f.altitudes])
    dev = stamps - np.round(stamps * 4.0) / 4.0
    assert dev.std() == pytest.approx(0.01, rel=0.15)
    assert len(f.fixes) == pytest.approx(2.0 * f.t[-1], abs=1.5)


def test_noise_statistics():
    cfg = SimConfig(fix_sigma_h_m=3.0, fix_sigma_v_m=5.0, baro_sigma_m=2.0, baro_bias_m=1.5,
                    velocity_sigma_mps=0.2, velocity_bias_sigma_mps=0.05, imu_sigma_mps2=0.05)
    f = simulate_flight(cfg, seed=11)
    truth_times = np.round(f.t, 6)

    def at(stamps, array):
        idx = np.searchsorted(truth_times, np.round(stamps, 6))
        return array[idx]

    fix = np.array([[s.lat_deg, s.lon_deg, s.alt_m] for s in f.fixes])
    true_geo = at([s.stamp for s in f.fixes], f.geodetic_true)
    n, e, d = pymap3d.geodetic2ned(*fix.T, *true_geo.T)
    tol = 4 / math.sqrt(2 * len(fix))
    assert np.std(n) == pytest.approx(3.0, rel=tol) and np.std(e) == pytest.approx(3.0, rel=tol)
    assert np.std(d) == pytest.approx(5.0, rel=tol)
    assert np.allclose(f.fixes[0].covariance_enu, np.diag([9.0, 9.0, 25.0]))

    true_h = at([s.stamp for s in f.altitudes], f.geodetic_true[:, 2])
    baro = np.array([s.alt_m for s in f.altitudes]) - true_h
    assert baro.mean() == pytest.approx(1.5, abs=4 * 2.0 / math.sqrt(len(baro)))
    assert baro.std() == pytest.approx(2.0, rel=4 / math.sqrt(2 * len(baro)))
    assert f.altitudes[0].var_m2 == 4.0

    for samples, attr, truth, sigma, bias in (
        (f.velocities, "v_ned", f.v_true_local, 0.2, f.true_noise["velocity_bias_mps"]),
        (f.imu, "a_ned", f.a_true_local, 0.05, f.true_noise["imu_bias_mps2"]),
    ):
        err = np.array([getattr(s, attr) for s in samples]) - at([s.stamp for s in samples], truth)
        m = len(err)
        assert np.allclose(err.mean(axis=0), bias, atol=4 * sigma / math.sqrt(m))
        assert np.allclose(err.std(axis=0), sigma, rtol=4 / math.sqrt(2 * m))
    assert np.linalg.norm(f.true_noise["velocity_bias_mps"]) > 0  # a bias was drawn


def test_reproducible_and_seed_dependent():
    a, b, c = simulate_flight(seed=5), simulate_flight(seed=5), simulate_flight(seed=6)
    assert np.array_equal(a.x_true, b.x_true)
    assert [s.lat_deg for s in a.fixes] == [s.lat_deg for s in b.fixes]
    assert not np.array_equal(a.x_true, c.x_true)


def test_sample_types(flight):
    assert all(isinstance(s, FixSample) for s in flight.fixes)
    assert all(isinstance(s, AltitudeSample) for s in flight.altitudes)
    assert flight.velocities[0].v_ned.shape == (3,) and flight.imu[0].a_ned.shape == (3,)


def test_truth_and_mode_interpolation(flight):
    i1 = switch_indices(flight)[0]
    t_mid = 0.5 * (flight.t[10] + flight.t[11])
    x = flight.truth_at([t_mid])[0]
    assert x[:3] == pytest.approx(0.5 * (flight.x_true[10, :3] + flight.x_true[11, :3]))
    assert flight.mode_at([flight.t[i1] - 0.05, flight.t[i1]]).tolist() == [HH_DT, TN_DT]
    gc = flight.x_in("great_circle")
    assert gc[:, 2] == pytest.approx(H0 - flight.geodetic_true[:, 2])
    with pytest.raises(ValueError, match="projection"):
        flight.x_in("mercator")


def test_scaled_flight_is_shorter_with_the_same_bank():
    full = simulate_flight(SimConfig(randomize_switches=False))
    short = simulate_flight(SimConfig(randomize_switches=False).scaled(0.25))
    assert short.t[-1] == pytest.approx(0.25 * full.t[-1], rel=0.05)
    max_bank = np.abs(full.attitude_rpy[:, 0]).max()
    assert np.abs(short.attitude_rpy[:, 0]).max() == pytest.approx(max_bank, rel=0.05)


@pytest.mark.parametrize("kwargs, message", [
    ({"fix_rate_hz": 0.0}, "fix_rate_hz"),
    ({"baro_sigma_m": -1.0}, "baro_sigma_m"),
    ({"earth": "round"}, "earth"),
    ({"dt": float("nan")}, "dt"),
    ({"turn_direction": "up"}, "turn_direction"),
])
def test_bad_config_is_a_clear_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        simulate_flight(SimConfig(**kwargs))


def test_bad_seed():
    with pytest.raises(ValueError, match="seed"):
        simulate_flight(seed=-1)
