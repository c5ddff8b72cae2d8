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
    ({"imu_rate_hz": -1.0}, "imu_rate_hz"),
    ({"baro_bias_sigma_m": -1.0}, "baro_bias_sigma_m"),
    ({"gap_every_s": (30.0, 20.0)}, "gap_every_s"),
    ({"gap_every_s": (20.0,)}, "gap_every_s"),
    ({"gap_duration_s": (0.0, 5.0)}, "gap_duration_s"),
])
def test_bad_config_is_a_clear_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        simulate_flight(SimConfig(**kwargs))


def test_bad_seed():
    with pytest.raises(ValueError, match="seed"):
        simulate_flight(seed=-1)


# Samples of simulate_flight(SimConfig(), seed=0) computed on main at 129ce45, before the
# surveillance regime and the eighth random stream were added: existing flights must not move.
MAIN_SEED0 = {
    "counts": (706, 3530, 7060, 7060),
    "fixes": {0: (0.0, 29.300025469846315, 90.89997845617529, 7207.942528680107),
              123: (123.0, 29.26380682975944, 91.03937736121868, 6770.748544949036),
              -1: (705.0, 29.28326737284056, 91.22719815097284, 5363.455415404897)},
    "altitudes": {7: (1.4000000000000001, 7193.6608324522285), -1: (705.8000000000001, 5360.001273292356)},
    "velocities": {5: (0.5, -32.648744946804115, 110.32373064314825, 3.342154836088448),
                   -1: (705.9000000000001, 8.786573828805563, -99.70233144669264, -0.17466909572023076)},
    "imu": {9: (0.9, 0.023821329432693557, -0.03646958947558634, 0.004463510159672967),
            -1: (705.9000000000001, 0.012583850571069644, 0.04263157911667691, 0.04317864336894041)},
    "velocity_bias_mps": [0.04025447361871178, -0.0956029608745193, -0.17483246242089878],
    "imu_bias_mps2": [0.009337796912588993, 0.01293634306772906, -0.0034795066393722026],
}


SAMPLE_ROW = {  # the numbers of one sample, by the flight's list name
    "fixes": lambda s: (s.stamp, s.lat_deg, s.lon_deg, s.alt_m),
    "altitudes": lambda s: (s.stamp, s.alt_m),
    "velocities": lambda s: (s.stamp, *s.v_ned),
    "imu": lambda s: (s.stamp, *s.a_ned),
}


def test_default_flight_unchanged_from_main():
    f = simulate_flight(SimConfig(), seed=0)
    assert (len(f.fixes), len(f.altitudes), len(f.velocities), len(f.imu)) == MAIN_SEED0["counts"]
    for name, row in SAMPLE_ROW.items():
        for i, expected in MAIN_SEED0[name].items():
            assert row(getattr(f, name)[i]) == pytest.approx(expected, rel=1e-13, abs=1e-13), (name, i)
    for key in ("velocity_bias_mps", "imu_bias_mps2"):
        assert f.true_noise[key] == pytest.approx(MAIN_SEED0[key], rel=1e-13)
    assert f.true_noise["baro_bias_m"] == 0.0 and f.gaps == [] and f.true_noise["gaps_s"] == []


def test_added_random_stream_leaves_the_first_seven():
    """simulate_flight spawns 8 SeedSequence children now (the 8th for the gaps): the first 7
    must be the children it spawned before."""
    for seed in (0, 5, 123):
        old = [np.random.default_rng(s).random(4) for s in np.random.SeedSequence(seed).spawn(7)]
        new = [np.random.default_rng(s).random(4) for s in np.random.SeedSequence(seed).spawn(8)]
        assert all(np.array_equal(a, b) for a, b in zip(old, new[:7], strict=True))
        assert not np.array_equal(new[7], new[6])


def test_baro_bias_sigma_draws_a_per_run_bias():
    cfg = SimConfig(baro_bias_m=60.0, baro_bias_sigma_m=20.0).scaled(0.1)
    biases = np.array([simulate_flight(cfg, seed=s).true_noise["baro_bias_m"] for s in range(60)])
    assert biases.mean() == pytest.approx(60.0, abs=4 * 20.0 / math.sqrt(60))
    assert biases.std(ddof=1) == pytest.approx(20.0, rel=4 / math.sqrt(2 * 60))
    # the realised bias is in the samples, and the other streams do not move
    f = simulate_flight(cfg, seed=3)
    g = simulate_flight(SimConfig(baro_bias_m=60.0).scaled(0.1), seed=3)
    offsets = np.array([a.alt_m - b.alt_m for a, b in zip(f.altitudes, g.altitudes, strict=True)])
    assert offsets == pytest.approx(f.true_noise["baro_bias_m"] - 60.0, abs=1e-9)
    assert g.true_noise["baro_bias_m"] == 60.0
    assert [s.lat_deg for s in f.fixes] == [s.lat_deg for s in g.fixes]
    # the draw: the bias stream (child 1), after the 3 velocity and 3 IMU bias draws
    rng_bias = np.random.default_rng(np.random.SeedSequence(3).spawn(8)[1])
    rng_bias.normal(size=6)
    assert f.true_noise["baro_bias_m"] == pytest.approx(60.0 + 20.0 * rng_bias.normal(), rel=1e-12)


@pytest.fixture(scope="module")
def surveillance_flights():
    return [simulate_flight(SimConfig.surveillance(), seed=s) for s in range(4)]


def in_gap(stamps, gaps):
    stamps = np.asarray(stamps)
    return np.any([(stamps >= t0) & (stamps <= t1) for t0, t1 in gaps], axis=0)


def test_surveillance_config():
    cfg = SimConfig.surveillance()
    assert (cfg.fix_rate_hz, cfg.velocity_rate_hz, cfg.baro_rate_hz, cfg.imu_rate_hz) == (1.0, 1.0, 1.0, 0.0)
    assert (cfg.fix_sigma_h_m, cfg.fix_sigma_v_m, cfg.velocity_sigma_mps) == (10.0, 10.0, 0.5)
    assert (cfg.baro_bias_m, cfg.baro_sigma_m) == (60.0, 8.0)
    assert cfg.gap_every_s == (20.0, 60.0) and cfg.gap_duration_s == (5.0, 20.0)
    assert cfg.randomize_switches and cfg.switch_stats == TABLE1
    assert SimConfig.surveillance(baro_sigma_m=3.0).baro_sigma_m == 3.0


def test_surveillance_gaps_and_rates(surveillance_flights):
    durations, spacings = [], []
    for f in surveillance_flights:
        t_end = f.t[-1]
        assert f.imu == [] and len(f.gaps) >= 5
        assert f.true_noise["gaps_s"] == [list(g) for g in f.gaps]
        t0s, t1s = np.array(f.gaps).T
        durations += (t1s - t0s).tolist()
        spacings += np.diff(np.concatenate([[0.0], t0s]))[:1].tolist() + (t0s[1:] - t1s[:-1]).tolist()
        assert t0s[-1] < t_end
        # 1 Hz on the whole seconds, all of them outside the gaps and none inside
        grid = np.arange(math.floor(t_end) + 1, dtype=float)
        expected = grid[~in_gap(grid, f.gaps)]
        for samples in (f.fixes, f.velocities, f.altitudes):
            stamps = np.array([s.stamp for s in samples])
            assert np.array_equal(stamps, expected)
            assert not in_gap(stamps, f.gaps).any()
    assert min(durations) >= 5.0 and max(durations) <= 20.0
    assert min(spacings) >= 20.0 and max(spacings) <= 60.0
    # uniform draws: the mean of U(5, 20) is 12.5 (std 4.33), of U(20, 60) 40 (std 11.5)
    assert np.mean(durations) == pytest.approx(12.5, abs=4 * 4.33 / math.sqrt(len(durations)))
    assert np.mean(spacings) == pytest.approx(40.0, abs=4 * 11.5 / math.sqrt(len(spacings)))


def test_surveillance_noise_levels(surveillance_flights):
    fix_err, vel_err, baro_err = [], [], []
    for f in surveillance_flights:
        idx = np.round(np.array([s.stamp for s in f.fixes]) / f.config.dt).astype(int)
        fix = np.array([[s.lat_deg, s.lon_deg, s.alt_m] for s in f.fixes])
        fix_err.append(np.column_stack(pymap3d.geodetic2ned(*fix.T, *f.geodetic_true[idx].T)))
        vel = np.array([s.v_ned for s in f.velocities])
        vel_err.append(vel - f.v_true_local[idx] - f.true_noise["velocity_bias_mps"])
        baro_err.append(np.array([s.alt_m for s in f.altitudes]) - f.geodetic_true[idx, 2])
    fix_err, vel_err, baro_err = np.concatenate(fix_err), np.concatenate(vel_err), np.concatenate(baro_err)
    m = len(fix_err)
    tol = 4 / math.sqrt(2 * m)
    assert np.allclose(fix_err.std(axis=0), 10.0, rtol=tol)
    assert np.allclose(fix_err.mean(axis=0), 0.0, atol=4 * 10.0 / math.sqrt(m))
    assert np.allclose(vel_err.std(axis=0), 0.5, rtol=tol)
    assert np.allclose(vel_err.mean(axis=0), 0.0, atol=4 * 0.5 / math.sqrt(m))
    assert baro_err.std() == pytest.approx(8.0, rel=tol)
    assert baro_err.mean() == pytest.approx(60.0, abs=4 * 8.0 / math.sqrt(m))
    assert all(f.true_noise["baro_bias_m"] == 60.0 for f in surveillance_flights)


def test_gaps_only_cut_samples_out():
    """A flight with gaps is the flight without them minus the samples in the gaps."""
    cfg = SimConfig.surveillance().scaled(0.3)
    f = simulate_flight(cfg, seed=2)
    g = simulate_flight(SimConfig.surveillance(gap_every_s=None).scaled(0.3), seed=2)
    assert f.gaps and g.gaps == [] and np.array_equal(f.x_true, g.x_true)
    for name in ("fixes", "velocities", "altitudes"):
        row = SAMPLE_ROW[name]
        kept = [row(s) for s in getattr(g, name) if not in_gap([s.stamp], f.gaps)[0]]
        assert 0 < len(kept) < len(getattr(g, name))
        assert [row(s) for s in getattr(f, name)] == kept
