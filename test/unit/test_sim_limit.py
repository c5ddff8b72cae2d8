"""Tests of the accuracy-limit filter and smoother (shepf_ros.sim.limit): the steady state against
the discrete Riccati equation, the RTS smoother against a batch solution, consistency (NEES)
and bias estimation on seeded simulated flights, and the surveillance (no-IMU) fallback."""
import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from scipy import linalg, stats

from shepf_ros.core.geodesy import Datum, geodetic_to_ned, ned_to_geodetic
from shepf_ros.estimation.samples import AltitudeSample, FixSample, ImuSample, VelocitySample
from shepf_ros.sim.limit import (
    LimitResult,
    kf_predict,
    kf_update,
    position_nees,
    rts_smooth,
    run_limit,
)
from shepf_ros.sim.simulator import SimConfig, simulate_flight

N_RUNS = 20
SAMPLE_ORDER = {VelocitySample: 0, ImuSample: 1, AltitudeSample: 2, FixSample: 3}  # as flight.samples()


@dataclass
class FakeFlight:
    """What run_limit reads of a flight: its config, datum and samples."""

    config: SimConfig
    datum: Datum
    stream: list

    def samples(self):
        return self.stream


def stationary_flight(cfg: SimConfig, steps: int, sensors: str = "fix", accel=(0.0, 0.0, 0.0),
                      v0=(0.0, 0.0, 0.0)) -> FakeFlight:
    """Noise-free samples at the datum, every 1 / fix_rate_hz: the first fix and velocity, then
    the named ``sensors`` ("fix", "velocity", "baro", joined by "+"), and the constant IMU
    acceleration ``accel`` (local axes) if the config has an IMU."""
    datum = cfg.datum
    stream = [VelocitySample(0.0, np.array(v0, float))]
    for k in range(steps):
        stamp = k / cfg.fix_rate_hz
        if cfg.imu_rate_hz > 0:
            stream.append(ImuSample(stamp, np.array(accel, float)))
        if k and "velocity" in sensors:
            stream.append(VelocitySample(stamp, np.array(v0, float)))
        if k and "baro" in sensors:
            stream.append(AltitudeSample(stamp, datum.h_m))
        if k == 0 or "fix" in sensors:
            stream.append(FixSample(stamp, datum.lat_deg, datum.lon_deg, datum.h_m))
    return FakeFlight(cfg, datum, stream)


@pytest.mark.parametrize("imu, sensors", [
    (True, "fix"), (False, "fix"), (True, "fix+velocity"), (True, "baro"),
], ids=["imu-fix", "cv-fix", "imu-fix+velocity", "imu-baro"])
def test_steady_state_gain_is_the_discrete_riccati_solution(imu, sensors):
    """Each axis of the filter at rest is a 1-D constant-velocity model; its steady-state gain
    must be the DARE one (scipy), through run_limit's own code path. Measurements: position
    (fix, or baro height = -d at the datum) and, with "velocity", the velocity (stacked rows)."""
    q_cv = 0.3  # [m^2/s^3], the fallback's white acceleration
    common = dict(velocity_bias_sigma_mps=0.0, imu_bias_sigma_mps2=0.0, fix_sigma_h_m=3.0, fix_sigma_v_m=5.0,
                  velocity_sigma_mps=0.2, baro_sigma_m=2.0)
    if imu:
        cfg = SimConfig(fix_rate_hz=10.0, imu_rate_hz=10.0, imu_sigma_mps2=0.05, **common)
    else:
        cfg = SimConfig(fix_rate_hz=1.0, imu_rate_hz=0.0, **common)
    result = run_limit(stationary_flight(cfg, 3000, sensors), smoother=False, accel_psd=q_cv)
    T = 1.0 / cfg.fix_rate_hz
    F = np.array([[1.0, T], [0.0, 1.0]])
    if imu:  # the held IMU white noise: exact zero-order-hold acceleration noise
        G = np.array([[T**2 / 2], [T]])
        Q = cfg.imu_sigma_mps2**2 * G @ G.T
    else:
        Q = q_cv * np.array([[T**3 / 3, T**2 / 2], [T**2 / 2, T]])
    if sensors == "baro":
        axes = [(2, np.array([[-1.0, 0.0]]), [cfg.baro_sigma_m**2])]  # h = h0 - d at the datum
    else:
        H = np.array([[1.0, 0.0], [0.0, 1.0]]) if "velocity" in sensors else np.array([[1.0, 0.0]])
        extra = [cfg.velocity_sigma_mps**2] if "velocity" in sensors else []
        axes = [(axis, H, [sigma**2, *extra])
                for axis, sigma in enumerate((cfg.fix_sigma_h_m, cfg.fix_sigma_h_m, cfg.fix_sigma_v_m))]
    for axis, H, r in axes:
        R = np.diag(r)
        X = linalg.solve_discrete_are(F.T, H.T, Q, R)  # predicted covariance
        K = X @ H.T @ np.linalg.inv(H @ X @ H.T + R)
        idx = [axis, 3 + axis]  # position and velocity of this axis
        P_post = result.P_filter[-1][np.ix_(idx, idx)]
        assert P_post @ H.T @ np.linalg.inv(R) == pytest.approx(K, rel=1e-7)  # optimal gain P+ H^T R^-1
        assert P_post == pytest.approx((np.eye(2) - K @ H) @ X, rel=1e-7)


def test_prior_is_the_first_samples_given_a_diffuse_velocity():
    """The closed-form prior (fix; velocity sample with its bias, correlated with b_v) equals a
    diffuse velocity prior updated with the first velocity sample; the bias priors are the
    config's."""
    cfg = SimConfig(fix_rate_hz=10.0, velocity_bias_sigma_mps=0.05, velocity_sigma_mps=0.1,
                    imu_bias_sigma_mps2=0.01, baro_bias_m=60.0, baro_bias_sigma_m=20.0)
    v0 = (30.0, -40.0, 2.0)
    r = run_limit(stationary_flight(cfg, 1, v0=v0), smoother=False)
    x, P = np.zeros(13), np.zeros((13, 13))
    P[:3, :3] = np.diag([9.0, 9.0, 25.0])
    P[3:6, 3:6] = 1e8 * np.eye(3)
    P[6:9, 6:9] = cfg.velocity_bias_sigma_mps**2 * np.eye(3)
    H = np.zeros((3, 13))
    H[:, 3:6], H[:, 6:9] = np.eye(3), np.eye(3)  # at the datum the local axes are the datum's
    x, P, _ = kf_update(x, P, np.array(v0), H, cfg.velocity_sigma_mps**2 * np.eye(3))
    assert r.x_filter[0, :9] == pytest.approx(x[:9], rel=1e-9, abs=1e-9)
    assert r.P_filter[0, :9, :9] == pytest.approx(P[:9, :9], rel=1e-5, abs=1e-12)
    assert r.x_filter[0, 9:] == pytest.approx([0, 0, 0, 60.0])
    assert np.diagonal(r.P_filter[0])[9:] == pytest.approx([1e-4] * 3 + [400.0])
    assert np.all(r.P_filter[0, 9:, :9] == 0)


def test_dead_reckoning_under_constant_acceleration_is_exact():
    """With no measurement after the first samples, the held-IMU prediction integrates a
    constant acceleration exactly: p = v0 t + a t^2 / 2, v = v0 + a t (near the datum)."""
    cfg = SimConfig(fix_rate_hz=10.0)
    a, v0 = np.array([1.0, 0.5, -0.2]), np.array([3.0, -2.0, 1.0])
    r = run_limit(stationary_flight(cfg, 11, sensors="", accel=a, v0=v0), smoother=False)
    t = r.t[:, None]
    assert r.t[-1] == pytest.approx(1.0)
    assert r.x_filter[:, :3] == pytest.approx(v0 * t + 0.5 * a * t**2, abs=1e-6)
    assert r.x_filter[:, 3:6] == pytest.approx(v0 + a * t, abs=1e-6)


def gaussian_model(rng, n_active: int, known: bool):
    """A small random linear model; with ``known`` a third state of zero variance that drives
    the others through F and enters the measurement (like a known bias)."""
    n = n_active + int(known)
    F = np.eye(n)
    F[:n_active, :n_active] = np.eye(n_active) + 0.3 * rng.normal(size=(n_active, n_active))
    A = rng.normal(size=(n_active, n_active))
    Q = np.zeros((n, n))
    Q[:n_active, :n_active] = 0.2 * A @ A.T + 0.05 * np.eye(n_active)
    H = rng.normal(size=(1, n))
    R = np.array([[0.4]])
    m0 = np.zeros(n)
    P0 = np.zeros((n, n))
    P0[:n_active, :n_active] = np.diag([2.0, 0.5][:n_active])
    if known:
        F[:n_active, -1] = [0.1, -0.2][:n_active]
        m0[-1] = 1.7
    return F, Q, H, R, m0, P0


@pytest.mark.parametrize("known", [False, True], ids=["two_states", "plus_a_known_state"])
def test_rts_smoother_equals_the_batch_gaussian(known):
    """5 steps of a 2-state linear model solved as one Gaussian over all 10 unknowns
    (information form) against kf_predict / kf_update + rts_smooth."""
    rng = np.random.default_rng(42)
    F, Q, H, R, m0, P0 = gaussian_model(rng, 2, known)
    b = np.concatenate([[0.3, -0.1], [0.0] * known])  # an input term
    z = rng.normal(size=(5, 1))
    n, steps = F.shape[0], 5
    xs, Ps, xps, Pps = [], [], [m0], [P0]
    x, P = m0, P0
    for k in range(steps):
        if k:
            x, P = kf_predict(x, P, F, Q, b)
            xps.append(x)
            Pps.append(P)
        x, P, _ = kf_update(x, P, z[k] - H @ x, H, R)
        xs.append(x)
        Ps.append(P)
    active = np.arange(n) < 2
    x_s, P_s = rts_smooth(np.array(xs), np.array(Ps), np.array(xps), np.array(Pps),
                          np.array([F] * steps), active if known else None)

    # batch: minimise the sum of the prior, dynamics and measurement quadratic forms
    a = active
    c = m0[~a]  # the known state (empty without)
    Fa, ba = F[np.ix_(a, a)], b[a] + F[np.ix_(a, ~a)] @ c
    Ha, za = H[:, a], z - (H[:, ~a] @ c)
    Qi, Ri = np.linalg.inv(Q[np.ix_(a, a)]), np.linalg.inv(R)
    m = int(a.sum())
    Lam = np.zeros((steps * m, steps * m))
    eta = np.zeros(steps * m)
    blk = [slice(k * m, (k + 1) * m) for k in range(steps)]
    P0i = np.linalg.inv(P0[np.ix_(a, a)])
    Lam[blk[0], blk[0]] += P0i
    eta[blk[0]] += P0i @ m0[a]
    for k in range(steps):
        Lam[blk[k], blk[k]] += Ha.T @ Ri @ Ha
        eta[blk[k]] += Ha.T @ Ri @ za[k]
    for k in range(steps - 1):  # x_{k+1} - Fa x_k - ba ~ N(0, Q)
        J = np.zeros((m, steps * m))
        J[:, blk[k]], J[:, blk[k + 1]] = -Fa, np.eye(m)
        Lam += J.T @ Qi @ J
        eta += J.T @ Qi @ ba
    cov = np.linalg.inv(Lam)
    mean = cov @ eta
    for k in range(steps):
        assert x_s[k, a] == pytest.approx(mean[blk[k]], rel=1e-9, abs=1e-12)
        assert P_s[k][np.ix_(a, a)] == pytest.approx(cov[blk[k], blk[k]], rel=1e-9, abs=1e-12)
    assert np.all(x_s[:, ~a] == c) and np.all(P_s[:, ~a, :] == 0)  # the known state stays known
    assert xs[-1] == pytest.approx(x_s[-1])  # the last smoothed step is the filtered one


@pytest.fixture(scope="module")
def seeded_runs():
    """The limit on N_RUNS short flights: per-run time-averaged position NEES, the errors, the
    trace check, and the bias estimates at the first step as z-scores against the truth."""
    out = {"nees_f": [], "nees_s": [], "err_f": [], "err_s": [], "trace_ok": [], "z_bv": [], "z_ba": []}
    for seed in range(N_RUNS):
        f = simulate_flight(SimConfig().scaled(0.3), seed=seed)
        r = run_limit(f)
        x_true = f.truth_at(r.t)
        out["nees_f"].append(position_nees(r, x_true))
        out["nees_s"].append(position_nees(r, x_true, smoothed=True))
        out["err_f"].append(r.position() - x_true[:, :3])
        out["err_s"].append(r.position(smoothed=True) - x_true[:, :3])
        tr_f = np.trace(r.P_filter, axis1=1, axis2=2)
        tr_s = np.trace(r.P_smooth, axis1=1, axis2=2)
        out["trace_ok"].append(bool(np.all(tr_s <= tr_f * (1 + 1e-12)))
                               and np.array_equal(r.P_smooth[-1], r.P_filter[-1]))
        sd = np.sqrt(np.diagonal(r.P_smooth[0]))
        out["z_bv"].append((r.x_smooth[0, 6:9] - f.true_noise["velocity_bias_mps"]) / sd[6:9])
        out["z_ba"].append((r.x_smooth[0, 9:12] - f.true_noise["imu_bias_mps2"]) / sd[9:12])
    return out


@pytest.mark.xdist_group("seeded_runs")  # one worker computes the module fixture, not each worker
@pytest.mark.parametrize("which", ["nees_f", "nees_s"], ids=["filter", "smoother"])
def test_position_nees_within_its_interval_over_seeded_runs(seeded_runs, which):
    """The per-run time average of the 3-dof position NEES has mean 3 over runs if the
    covariance is right. Within a run the errors are strongly correlated in time, so the
    interval is a t interval over the N_RUNS run means (99 %), not chi-square over all steps."""
    per_run = np.array(seeded_runs[which])
    half = stats.t.ppf(0.995, per_run.size - 1) * per_run.std(ddof=1) / math.sqrt(per_run.size)
    assert half < 1.5  # the interval is informative
    assert abs(per_run.mean() - 3.0) <= half, (per_run.mean(), half)


@pytest.mark.xdist_group("seeded_runs")
def test_smoother_covariance_and_error_below_the_filter(seeded_runs):
    assert all(seeded_runs["trace_ok"])  # trace(P_smooth) <= trace(P_filter) at every step
    rmse_f = np.sqrt((np.concatenate(seeded_runs["err_f"]) ** 2).mean(axis=0))
    rmse_s = np.sqrt((np.concatenate(seeded_runs["err_s"]) ** 2).mean(axis=0))
    assert np.all(rmse_s < 0.8 * rmse_f), (rmse_f, rmse_s)


@pytest.mark.xdist_group("seeded_runs")
@pytest.mark.parametrize("key", ["z_bv", "z_ba"], ids=["velocity_bias", "imu_bias"])
def test_biases_estimated_within_their_sigma(seeded_runs, key):
    """The realised per-run biases (never shown to the filter) against the smoothed estimates."""
    z = np.concatenate(seeded_runs[key])
    assert np.abs(z).max() < 4.0
    assert np.sqrt(np.mean(z**2)) == pytest.approx(1.0, abs=0.3)


def test_baro_bias_estimated():
    cfg = SimConfig(baro_bias_m=60.0, baro_bias_sigma_m=20.0).scaled(0.3)
    for seed in range(3):
        f = simulate_flight(cfg, seed=seed)
        r = run_limit(f)
        sd = math.sqrt(r.P_smooth[0, 12, 12])
        assert sd < 0.05 * 20.0  # the fixes observe it well
        assert abs(r.x_smooth[0, 12] - f.true_noise["baro_bias_m"]) < 4 * sd


def test_reads_the_config_never_the_realised_noise():
    f = simulate_flight(SimConfig().scaled(0.1), seed=1)
    a = run_limit(f)
    b = run_limit(replace(f, true_noise={}))
    assert np.array_equal(a.x_filter, b.x_filter) and np.array_equal(a.P_smooth, b.P_smooth)


def test_several_measurements_at_one_stamp():
    """Each fix given twice at its stamp is one fix of half the variance; the measurements of
    a stamp may come in any order (the baro row is linearised consistently)."""
    f = simulate_flight(SimConfig().scaled(0.1), seed=2)
    twice = FakeFlight(f.config, f.datum, sorted(f.samples() + f.fixes, key=lambda s: s.stamp))
    half = replace(f, config=replace(f.config, fix_sigma_h_m=f.config.fix_sigma_h_m / math.sqrt(2),
                                     fix_sigma_v_m=f.config.fix_sigma_v_m / math.sqrt(2)))
    a, b = run_limit(twice), run_limit(half)
    assert np.array_equal(a.t, b.t)
    assert a.x_smooth == pytest.approx(b.x_smooth, rel=1e-9, abs=1e-9)
    assert a.P_filter == pytest.approx(b.P_filter, rel=1e-7, abs=1e-15)
    reverse = sorted(f.samples(), key=lambda s: (s.stamp, -SAMPLE_ORDER[type(s)]))  # fix first at a stamp
    reordered = FakeFlight(f.config, f.datum, reverse)
    c, d = run_limit(f), run_limit(reordered)
    assert c.x_filter == pytest.approx(d.x_filter, rel=1e-9, abs=1e-7)


def test_same_estimates_with_the_datum_60_km_away():
    """The samples do not depend on the datum: with another datum ~60 km off (tangent planes
    turned by ~0.5 deg) the estimates, taken back to the flight's datum, are the same."""
    f = simulate_flight(SimConfig().scaled(0.3), seed=5)
    far = Datum(f.datum.lat_deg + 0.4, f.datum.lon_deg - 0.5, f.datum.h_m - 500.0)
    a, b = run_limit(f), run_limit(replace(f, datum=far))
    for smoothed in (False, True):
        back = np.column_stack(geodetic_to_ned(*ned_to_geodetic(*b.position(smoothed).T, far), f.datum))
        assert back == pytest.approx(a.position(smoothed), abs=1e-4)
        tr_a = np.trace(a.position_cov(smoothed), axis1=1, axis2=2)
        assert np.trace(b.position_cov(smoothed), axis1=1, axis2=2) == pytest.approx(tr_a, rel=1e-6)


def test_surveillance_fallback_runs_and_is_sane():
    """No IMU: the constant-velocity fallback. Better than the 10 m fixes, covariance that
    grows through each reception gap, and not wildly inconsistent."""
    f = simulate_flight(SimConfig.surveillance(), seed=3)
    r = run_limit(f)
    x_true = f.truth_at(r.t)
    for smoothed in (False, True):
        rmse = np.sqrt(((r.position(smoothed) - x_true[:, :3]) ** 2).mean(axis=0))
        assert np.all(rmse < 0.6 * 10.0), rmse
        assert 1.0 < position_nees(r, x_true, smoothed) < 6.0
    assert np.all(r.P_filter[:, 9:12, :] == 0)  # no IMU: b_a is not estimated
    tr = np.trace(r.position_cov(), axis1=1, axis2=2)
    for t0, t1 in f.gaps[:-1]:
        before, after = np.searchsorted(r.t, t0) - 1, np.searchsorted(r.t, t1)
        assert r.t[after] - r.t[before] >= t1 - t0
        assert after == before + 1  # one prediction over the gap
        assert tr[after] > tr[before]  # the covariance grew more than the first fix after it took off


def test_psi_and_nees_helpers():
    x = np.zeros((2, 13))
    x[:, 3:5] = [[3.0, 4.0], [-1.0, -1.0]]
    P = np.tile(np.eye(13), (2, 1, 1))
    P[:, 3, 3], P[:, 4, 4] = 0.5, 2.0
    r = LimitResult(np.array([0.0, 1.0]), x, P)
    psi, var = r.psi()
    assert psi == pytest.approx([math.atan2(4, 3), 1.25 * math.pi])
    assert var[0] == pytest.approx((16 * 0.5 + 9 * 2.0) / 625)  # (-ve, vn) / V^2 propagated
    truth = np.zeros((2, 4))
    truth[:, :3] = [[1.0, 2.0, 2.0], [0.0, 0.0, 0.0]]
    assert position_nees(r, truth, mean=False) == pytest.approx([9.0, 0.0])
    assert position_nees(r, truth) == pytest.approx(4.5)
    with pytest.raises(ValueError, match="smoother"):
        r.position(smoothed=True)
