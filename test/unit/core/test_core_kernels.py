"""The compiled kernels (core.kernels) against the numpy reference they replace.

Oracle: the same bank / linalg function run with ``kernels.using("numpy")`` (the numpy
implementation that ``SHEPF_KERNELS=numpy`` selects), on random batches: angle states near
0 / 2 pi, every sub-model (turning / level), every measurement row kind, both projections,
W0c >= 0 and W0c < 0, and the layouts with and without the optional states. The fix rows'
second-order geodesy is tested against the exact geodesy (geodesy.py) within its stated bound.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shepf_ros.core import bank, kernels, linalg, mode_kind
from shepf_ros.core.bank import StepContext
from shepf_ros.core.dynamics import input_map
from shepf_ros.core.estimators import make_estimator
from shepf_ros.core.filter_config import FilterConfig
from shepf_ros.core.geodesy import Datum, geodetic_residual_to_metres, ned_to_geodetic
from shepf_ros.core.model_file import load_model
from shepf_ros.core.noise import initial_noise
from shepf_ros.core.observation import Observer
from shepf_ros.core.types import Measurement

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba kernels not available")
TOL = 1e-9
# Results downstream of the fix rows: the reference evaluates them through ECEF coordinates of
# ~6.4e6 m (one ulp = 9.3e-10 m) and latitudes in degrees, so it is itself only good to ~3e-9 m;
# the kernels' expansion avoids that rounding. Two references would differ by as much.
TOL_FIX = 3e-8


def close(a, b, tol=TOL):
    """|a - b| <= tol max(1, |b|) elementwise."""
    a, b = np.asarray(a), np.asarray(b)
    err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
    assert err.max() <= tol, float(err.max())


def models():
    """name -> (model, the filter's settings)."""
    base = load_model()
    paper = load_model("base_turn_paper")
    low_alpha = dataclasses.replace(base.filter_defaults, alpha=0.5)  # W0c < 0: the downdate branch
    return {"base_turn": (base, base.filter_defaults), "paper": (paper, paper.filter_defaults),
            "w0c_negative": (base, low_alpha)}


def random_bank(model, B, rng, spread=20.0):
    """B filters near 40 km out, psi near 0 / 2 pi for a third of them, random lower factors."""
    layout = model.layout
    n = layout.dim
    x = np.zeros((B, n))
    x[:, 0] = 25e3 + rng.normal(0, spread, B)
    x[:, 1] = -31e3 + rng.normal(0, spread, B)
    x[:, 2] = -1800.0 + rng.normal(0, spread / 2, B)
    near_zero = rng.uniform(-0.05, 0.05, B) % (2 * np.pi)
    x[:, 3] = np.where(rng.random(B) < 0.33, near_zero, rng.uniform(0, 2 * np.pi, B))
    if layout.has("omega"):
        x[:, layout.index("omega")] = rng.normal(0, 0.02, B)
    if layout.has("bv_n"):
        x[:, layout.indices_of(("bv_n", "bv_e", "bv_d"))] = rng.normal(0, 0.3, (B, 3))
    if layout.has("b_baro"):
        x[:, layout.index("b_baro")] = rng.normal(60, 5, B)
    scale = np.sqrt(model.P0)
    L = np.tril(rng.normal(0, 0.3, (B, n, n)))
    L[:, np.arange(n), np.arange(n)] = rng.uniform(0.5, 1.5, (B, n))
    S = L * scale[None, :, None]
    return x, S


def context(model, rng, dt=0.1, velocity=(-40.0, 70.0, 3.0)):
    datum = model.datum
    lat, lon, h = ned_to_geodetic(25e3, -31e3, -1800.0, datum)
    A = input_map(model.projection, float(lat), float(lon), float(h), datum)
    u = np.array([*velocity, 1.5, 0.8, 0.1]) + rng.normal(0, 0.1, 6)
    return StepContext(u, dt, A, A)


def both(fn):
    with kernels.using("numba"):
        a = fn()
    with kernels.using("numpy"):
        b = fn()
    return a, b


@pytest.mark.parametrize("name", ["base_turn", "paper", "w0c_negative"])
@pytest.mark.parametrize("dt", [0.1, 20.0])  # 20 s: turn angles beyond the sinc series
@pytest.mark.parametrize("velocity", [(-40.0, 70.0, 3.0), (-1.2, 1.5, 0.2)])  # cruise; slow (the blend)
def test_time_update_kernel_equals_numpy(name, dt, velocity):
    """Sigma-point headings up to ~0.45 rad from the centre's: both the rotation series and
    the direct cosine / sine (beyond ROT_SERIES_MAX) are exercised. At ~1.9 m/s the sigma
    points' speeds (velocity bias states) span the slow step, the blend and the step along psi."""
    model, settings = models()[name]
    rng = np.random.default_rng(1)
    B = 37  # not a multiple of the tile
    x, S = random_bank(model, B, rng)
    if model.layout.has("omega"):
        x[:, model.layout.index("omega")] = rng.normal(0, 0.03, B)
    mode = rng.integers(0, len(model.modes), B)
    ctx = context(model, rng, dt, velocity)
    ns = initial_noise(model, settings)
    sw = bank.sigma_weights(model, settings)
    (xk, Sk, fk), (xn, Sn, fn) = both(lambda: bank.predict(model, ns, x, S, mode, ctx, sw))
    assert fk == fn == 0
    d = xk - xn
    d[:, 3] = (d[:, 3] + np.pi) % (2 * np.pi) - np.pi
    close(xn + d, xn)
    assert np.all((xk[:, 3] >= 0) & (xk[:, 3] < 2 * np.pi))
    close(Sk, Sn)
    if name == "w0c_negative":
        assert sw.Wc[0] < 0


@pytest.mark.parametrize("name", ["base_turn", "paper", "w0c_negative"])
@pytest.mark.parametrize("dt", [0.1, 20.0])  # 20 s: psi's spread capped (its column of C scaled)
@pytest.mark.parametrize("velocity", [(-40.0, 70.0, 3.0), (-1.2, 1.5, 0.2)])
def test_time_update_cross_covariance_kernel_equals_numpy(name, dt, velocity):
    """The smoother's record (``cross``): the kernel's prior-predicted cross-covariance C is the
    numpy reference's (sr_ukf.time_update's, then scaled with the psi cap) to 1e-10 of each
    filter's largest |C|, in every kind of mode (turning or not, level or not); x and S are
    the ones the kernel gives without C."""
    model, settings = models()[name]
    rng = np.random.default_rng(2)
    B = 37
    x, S = random_bank(model, B, rng)
    if model.layout.has("omega"):
        x[:, model.layout.index("omega")] = rng.normal(0, 0.03, B)
    mode = rng.permutation(np.arange(B) % len(model.modes))
    kind = model.kinds[mode]
    kinds = set(zip(mode_kind.turning(kind), mode_kind.level(kind), strict=True))
    assert kinds == {(turn, level) for turn in (False, True) for level in (False, True)}
    ctx = context(model, rng, dt, velocity)
    ns = initial_noise(model, settings)
    sw = bank.sigma_weights(model, settings)
    (xk, Sk, fk, Ck), (xn, Sn, fn, Cn) = both(lambda: bank.predict(model, ns, x, S, mode, ctx, sw,
                                                                    cross=True))
    assert fk == fn == 0
    err = np.abs(Ck - Cn).max(axis=(1, 2)) / np.abs(Cn).max(axis=(1, 2))
    assert err.max() <= 1e-10, float(err.max())
    with kernels.using("numba"):
        x1, S1, _ = bank.predict(model, ns, x, S, mode, ctx, sw)
    assert np.array_equal(xk, x1) and np.array_equal(Sk, S1)
    if dt == 20.0:  # the cap is exercised
        assert np.any(np.sqrt(np.sum(Sn[:, 3, :] ** 2, axis=-1)) >= bank.PSI_MAX_SD * (1 - 1e-12))


def measurement(model, rng, rows="all"):
    datum = model.datum
    lat, lon, h = ned_to_geodetic(25e3 + rng.normal(0, 5), -31e3 + rng.normal(0, 5), -1800.0, datum)
    parts = {"fix": Measurement.fix(float(lat), float(lon), float(h)),
             "fix2d": Measurement.fix(float(lat), float(lon)),
             "baro": Measurement.baro(float(h) + 60.0),
             "track": Measurement.track([-40.5, 69.0, 3.0]),
             "slow": Measurement.track([2.0, 1.0, 0.0]),  # sigma-point tracks beyond the atan series
             "imu": Measurement.imu([1.4, 0.9, 0.0])}
    keys = {"all": ("fix", "baro", "track", "imu"), "fix": ("fix",), "fix2d": ("fix2d",), "baro": ("baro",),
            "track": ("track", "imu"), "fix_track": ("fix", "track"), "slow_track": ("slow",)}[rows]
    y = parts[keys[0]]
    for k in keys[1:]:
        y = y.merge(parts[k])
    return y


@pytest.mark.parametrize("name", ["base_turn", "paper", "w0c_negative"])
@pytest.mark.parametrize("rows", ["all", "fix", "fix2d", "baro", "track", "fix_track", "slow_track"])
@pytest.mark.parametrize("spread", [3.0, 2000.0])  # the second-order geodesy, and the exact one
def test_measurement_update_kernel_equals_numpy(name, rows, spread):
    model, settings = models()[name]
    rng = np.random.default_rng(2)
    B = 21
    x, S = random_bank(model, B, rng, spread)
    if spread > 100:
        S = S * 10.0
    ctx = context(model, rng)
    obs = Observer(model.datum, model.projection, model.layout)
    y = measurement(model, rng, rows)
    ns = initial_noise(model, settings)
    sw = bank.sigma_weights(model, settings)
    w = rng.dirichlet(np.ones(B))
    tol = TOL_FIX if rows in ("all", "fix", "fix2d", "fix_track", "baro") else TOL
    for adaptive, gate in ((True, None), (False, None), (True, 1e-300), (True, 0.5)):
        cfg = FilterConfig("test", None, adaptive, False, settings)
        rk, rn = both(lambda cfg=cfg, gate=gate: bank.update(model, obs, cfg, ns, x, S, w, y, ctx, sw, gate))
        assert rk.rejected == rn.rejected and rk.n_rows == rn.n_rows
        assert rk.n_fallback == rn.n_fallback
        d = rk.x - rn.x
        d[:, 3] = (d[:, 3] + np.pi) % (2 * np.pi) - np.pi
        close(rn.x + d, rn.x, tol)
        close(rk.S, rn.S, tol)
        close(rk.log_lik, rn.log_lik, tol)
        close(rk.nis, rn.nis, tol)
        close(rk.noise.beta, rn.noise.beta, tol)


def test_predicted_measurement_every_row_kind():
    """The kernel's predicted rows, spreads and cross-covariances themselves (not only the update)."""
    model, settings = models()["base_turn"]
    rng = np.random.default_rng(3)
    x, S = random_bank(model, 19, rng, 5.0)
    ctx = context(model, rng)
    obs = Observer(model.datum, model.projection, model.layout)
    y = measurement(model, rng, "all")
    sw = bank.sigma_weights(model, settings)
    rows = obs.rows(y, ctx.A_end, ctx.u[:3])
    assert rows.tolist() == [0, 1, 2, 3, 4, 5]
    with kernels.using("numba"):
        pk = bank._predict_measurement_kernel(obs, x, S, y, rows, ctx, sw)
    pn = bank.predict_measurement(x, S, lambda X: obs.predict(X, y, rows, ctx.A_end, ctx.u[:3]), sw,
                                  model.layout.residual)
    b = np.arange(x.shape[0])
    Dz = pk.Dz[b // kernels.TILE, :, :, b % kernels.TILE]  # the kernel's tiles, untiled
    for a, ref in ((pk.zm, pn.zm), (Dz, pn.Dz), (pk.Pzz, pn.Pzz), (pk.Pxz, pn.Pxz)):
        close(a, ref, 1e-8)  # metres of the fix rows: the numpy path's own rounding is ~3e-9 m


def test_mixture_moments_and_cholupdate_kernels():
    model, settings = models()["base_turn"]
    rng = np.random.default_rng(4)
    x, S = random_bank(model, 50, rng)
    w = rng.dirichlet(np.ones(50))
    (mk, Pk), (mn, Pn) = both(lambda: bank.mixture_moments(x, S, w, model))
    close(mk, mn)
    close(Pk, Pn)
    v = rng.normal(0, 0.5, x.shape)
    sign = np.where(rng.random(50) < 0.5, 1.0, -1.0)
    (Uk, fk), (Un, fn) = both(lambda: linalg.cholupdate(S, v, sign))
    assert fk == fn and fk > 0  # some downdates lose definiteness: the same fallback on both paths
    close(Uk, Un)


def test_failed_factor_goes_to_the_numpy_fallback():
    """A filter whose downdate (W0c < 0) fails is redone by the reference: same state, same count."""
    model, settings = models()["w0c_negative"]
    rng = np.random.default_rng(5)
    x, S = random_bank(model, 9, rng)
    S[4] *= 1e-9  # a factor far below the spread its sigma points acquire
    mode = np.zeros(9, int)
    ctx = context(model, rng, dt=5.0)
    ns = initial_noise(model, settings)
    sw = bank.sigma_weights(model, settings)
    (xk, Sk, fk), (xn, Sn, fn) = both(lambda: bank.predict(model, ns, x, S, mode, ctx, sw))
    assert fk == fn
    close(Sk, Sn)
    close(xk, xn)


@pytest.mark.parametrize("cross", [False, True])
def test_filters_the_time_update_kernel_refuses_are_redone_by_numpy(monkeypatch, cross):
    """Filters the kernel flags (``ok`` False; here forced, their outputs spoilt) get the numpy
    reference's x, S and, with ``cross``, C; the others keep the kernel's."""
    model, settings = models()["base_turn"]
    rng = np.random.default_rng(7)
    x, S = random_bank(model, 11, rng)
    mode = np.arange(11) % len(model.modes)
    ctx = context(model, rng)
    ns = initial_noise(model, settings)
    sw = bank.sigma_weights(model, settings)
    compiled = kernels.time_update
    refused = [2, 9]

    def failing(*args):
        compiled(*args)
        x_out, S_out, C_out, ok = args[-4:]
        x_out[refused], S_out[refused], ok[refused] = np.nan, np.nan, False
        if cross:
            C_out[refused] = np.nan

    (xk, Sk, _, *Ck), (xn, Sn, _, *Cn) = both(lambda: bank.predict(model, ns, x, S, mode, ctx, sw,
                                                                  cross=cross))
    monkeypatch.setattr(kernels, "time_update", failing)
    with kernels.using("numba"):
        xf, Sf, _, *Cf = bank.predict(model, ns, x, S, mode, ctx, sw, cross=cross)
    assert np.array_equal(xf[refused], xn[refused]) and np.array_equal(Sf[refused], Sn[refused])
    kept = np.setdiff1d(np.arange(11), refused)
    assert np.array_equal(xf[kept], xk[kept]) and np.array_equal(Sf[kept], Sk[kept])
    assert len(Cf) == cross
    if cross:
        assert np.array_equal(Cf[0][refused], Cn[0][refused]) and np.array_equal(Cf[0][kept], Ck[0][kept])


@pytest.mark.parametrize("lat0", [0.0, 29.3, 60.0, 80.0, -45.0])
def test_second_order_geodesy_within_its_bound(lat0):
    """GEO_POLY against the exact geodesy (geodesy.py): the error at distance r from the
    expansion point stays below kernels.poly_error_bound(r), which is below 1e-6 m within
    ~300 m of the point (at 29 deg), and the bank uses it only below POLY_TOLERANCE_M."""
    datum = Datum(lat0, 90.9, 3567.5)
    obs = Observer(datum, "tangent_plane", load_model().layout)
    rng = np.random.default_rng(6)
    for _ in range(5):
        p0 = np.array([rng.normal(0, 30e3), rng.normal(0, 30e3), rng.uniform(-10e3, 1e3)])
        lat_y, lon_y, h_y = (float(v) for v in ned_to_geodetic(*(p0 + rng.normal(0, 30, 3)), datum))
        y = Measurement.fix(lat_y, lon_y, h_y)
        rows = y.rows
        x = p0[None, :].repeat(2, 0)
        S = np.zeros((2, 9, 9))
        mode, geo = bank._geodesy(obs, y, rows, x, S, 3.0)
        assert mode == kernels.GEO_POLY
        for r in (1.0, 30.0, 300.0, 3000.0):
            d = rng.normal(size=(100, 3))
            P = p0 + r * d / np.linalg.norm(d, axis=1)[:, None]
            lat, lon, h = ned_to_geodetic(P[:, 0], P[:, 1], P[:, 2], datum)
            dn, de = geodetic_residual_to_metres(lat - lat_y, lon - lon_y, lat_y, h_y)
            exact = np.stack([dn, de, h], axis=1)
            poly = np.array([kernels._fix_rows_poly(p, geo) for p in P])
            err = np.abs(poly - exact).max()
            bound = kernels.poly_error_bound(r, lat_y)
            assert err <= bound + 1e-8, (r, err, bound)  # 1e-8: the exact path's own rounding
    assert kernels.poly_error_bound(300.0, 29.3) < 1e-6
    assert bank.POLY_TOLERANCE_M <= 1e-8


def test_wide_cloud_uses_the_exact_geodesy():
    model = load_model()
    obs = Observer(model.datum, model.projection, model.layout)
    rng = np.random.default_rng(7)
    y = measurement(model, rng, "fix")
    x, S = random_bank(model, 5, rng, 5.0)
    assert bank._geodesy(obs, y, y.rows, x, S, 3.0)[0] == kernels.GEO_POLY
    x[0, 0] += 500.0
    assert bank._geodesy(obs, y, y.rows, x, S, 3.0)[0] == kernels.GEO_TANGENT


@pytest.mark.parametrize("method", ["asr_upf", "imm_ukf", "asr_ukf"])
def test_estimator_on_a_flight_equals_numpy(method, short_flight):
    """A whole run: the compiled kernels and the numpy reference give the same estimates."""
    from core_helpers import run_estimator

    model = load_model()

    def run():
        est = make_estimator(model, method, particles=30, seed=3)
        out = run_estimator(est, short_flight, t_end=short_flight.t[0] + 120.0)
        return np.array([np.concatenate([e.x, e.P.ravel(), e.mode_probabilities]) for e in out])

    a, b = both(run)
    assert a.shape == b.shape and a.shape[0] > 500
    err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
    assert err.max() <= 1e-6, float(err.max())


def test_smoother_record_moments_kernels_equal_numpy():
    """The smoother's record of a particle step (bank.transition_summary,
    bank.factor_group_moments) against smoother_forward's numpy: candidates in 3 of 4 modes
    (one empty, one whose weights are all zero: uniform within it), psi on both sides of 0 /
    2 pi, a cross-covariance or none (a step without prediction)."""
    model, _ = models()["base_turn"]
    rng = np.random.default_rng(11)
    C = 60
    x0, S0 = random_bank(model, C, rng)
    xp, Sp = random_bank(model, C, rng)
    cross = rng.normal(0.0, 2.0, (C, model.layout.dim, model.layout.dim))
    src = rng.integers(0, 4, C)
    dst = rng.choice([0, 2, 3], C)
    w = rng.dirichlet(np.ones(C))
    w[dst == 3] = 0.0
    for Cx in (cross, None):
        k, n = both(lambda Cx=Cx: bank.transition_summary(model.layout, 4, src, dst, w, x0, S0, xp, Sp, Cx))
        assert len(k) == len(n) == 11
        for a, b in zip(k, n, strict=True):
            assert a.shape == b.shape
            close(a, b)
    for groups in (4, 1):
        k, n = both(lambda g=groups: bank.factor_group_moments(model.layout, xp, Sp, w + 0.01, dst % g, g))
        for a, b in zip(k, n, strict=True):
            close(a, b)
        if groups == 4:  # mode 1 has no candidate: zero moments on both paths
            assert not k[0][1].any() and not k[1][1].any()


def test_smoothed_flight_equals_numpy(short_flight):
    """A whole smoothed run (asr_upf, its steps recorded): the same smoothed track with the
    compiled kernels as with the numpy reference."""
    from core_helpers import run_estimator, smoothed_arrays

    from shepf_ros.core import smoother

    model = load_model()

    def run():
        est = make_estimator(model, "asr_upf", particles=30, seed=5, record_transitions=True)
        rec = smoother.SmoothingRecorder(model.layout, model.mode_names, dtype=np.float64)
        for e in run_estimator(est, short_flight, t_end=short_flight.t[0] + 60.0):
            rec.add_estimate(e)
        t, x, P, p = smoothed_arrays(rec)
        return np.column_stack([t, x, P.reshape(len(t), -1), p])

    a, b = both(run)
    assert a.shape == b.shape and a.shape[0] > 500
    err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
    assert err.max() <= 1e-6, float(err.max())


def test_kernels_are_compiled_at_import_with_fixed_signatures():
    """No compilation during a step: every kernel was compiled (or loaded from the cache) at
    import for one signature, and a call with other types is refused instead of compiled."""
    for k in (kernels.time_update, kernels.predict_meas, kernels.correct, kernels.cholupdate,
              kernels.fix_expansion, kernels.cloud_radius, kernels.input_maps, kernels.group_moments,
              kernels.cross_moments):
        assert len(k.signatures) == 1
    with pytest.raises(TypeError):
        kernels.group_moments(np.zeros((2, 3), np.float32), np.zeros((2, 3, 3)), np.ones(2),
                              np.zeros(2, np.int64), np.zeros(1, np.int64), 0, np.zeros((1, 3)),
                              np.zeros((1, 3, 3)), np.zeros((2, 3)))


def test_backend_switch():
    assert kernels.backend() in ("numba", "numpy")
    with kernels.using("numpy"):
        assert not kernels.enabled()
    with pytest.raises(ValueError):
        kernels.set_backend("fortran")
    assert math.isfinite(kernels.COMPILE_SECONDS)


def test_step_context_input_maps_kernel_equals_numpy():
    """estimators.step_context's tangent-plane input maps (compiled) against dynamics.input_map."""
    from shepf_ros.core.estimators import EstimatorState, step_context

    model = load_model()
    obs = Observer(model.datum, model.projection, model.layout)
    rng = np.random.default_rng(8)
    for dt in (0.0, 0.1, 30.0):
        x, S = random_bank(model, 1, rng, 3000.0)
        state = EstimatorState(0.0, None, initial_noise(model, model.filter_defaults), x[0], S[0] @ S[0].T, 0)
        u = np.array([-40.0, 70.0, 3.0, 0.5, 0.3, 0.0]) * rng.uniform(0.5, 2.0)
        ck, cn = both(lambda state=state, u=u, dt=dt: step_context(model, obs, state, u, dt))
        for a, b in ((ck.A_mid, cn.A_mid), (ck.A_end, cn.A_end)):
            close(a, b, 1e-12)


def test_a_numba_without_the_cache_internals_falls_back_to_plain_caching(monkeypatch):
    """compilation.py stamps numba's cache with the package digest through numba.core.caching;
    a numba whose internals differ must leave the kernels compiling (plain cache=True)."""
    from numba.core import caching

    from shepf_ros.core.kernels import compilation

    assert compilation._stamped_cache_class() is not None  # this numba: the stamped cache
    monkeypatch.delattr(caching, "CompileResultCacheImpl")  # as if a numba release renamed it
    assert compilation._stamped_cache_class() is None
    monkeypatch.setattr(compilation, "_FUNCTION_CACHE", None)
    twice = compilation.jit(lambda v: 2.0 * v)  # plain numba caching (where numba finds a cache directory)
    assert twice(3.0) == 6.0


def guard_cases(model, B, rng):
    """Modes src (B,), features f (B, 6) and covariances Cf (B, 6, 6) around the guards of every
    group: each filter in the source mode of one guard and within ~2 sigma of its threshold (angle
    rows shifted by +-360 deg), covariances from none to large beside the guard's Sigma (so
    correlations up to |rho| ~ 1, the rows the kernel leaves to the reference)."""
    groups = ((model.guards, np.arange(len(model.modes))), (model.lateral_guards, model.lateral_index),
              (model.vertical_guards, model.vertical_index))
    guards = [(g, index) for group, index in groups for g in group]
    src, f, Cf = np.zeros(B, np.int64), np.zeros((B, 6)), np.zeros((B, 6, 6))
    for b in range(B):
        g, index = guards[rng.integers(len(guards))]
        src[b] = rng.choice(np.flatnonzero(index == g.src))
        target = g.mu + rng.normal(0.0, 2.0, g.mu.size) * np.sqrt(np.diag(g.Sigma))
        fc = np.linalg.lstsq(g.L_read, target, rcond=None)[0]
        if g.L[:, 3].any():
            fc[list(g.columns).index(3)] += 360.0 * rng.integers(-1, 2)
        f[b, g.columns] = fc
        rank = 1 if b % 3 == 0 else 6  # rank one: the features' errors (nearly) tied, |rho| ~ 1
        Q = rng.normal(0.0, 1.0, (6, rank)) * np.sqrt(np.max(np.diag(g.Sigma))) * 10.0 ** rng.uniform(-3, 1.5)
        Cf[b] = Q @ Q.T
    return src, f, Cf


@pytest.mark.parametrize("name", ["aircraft", "base_turn", "three_rows"])
def test_guard_rows_kernel_equals_numpy(name):
    """transitions.guard_matrix with the compiled guard probabilities (kernels.guards) against its
    numpy reference (Owen's T for two rows, scipy's QMC for three), with rows of either kind:
    one and two rows, angle rows, and correlations the kernel leaves to the reference."""
    from shepf_ros.core.hybrid_model import Guard
    from shepf_ros.core.transitions import guard_matrix

    model = load_model("aircraft" if name == "aircraft" else "base_turn")
    if name == "three_rows":  # a mode guard on three features (no shipped model has one)
        L = np.zeros((3, 6))
        L[0, 2], L[1, 3], L[2, 5] = 1.0, -1.0, 1.0
        extra = Guard(0, 1, L, np.array([-1800.0, -90.0, 0.5]), np.diag([9.0, 4.0, 0.25]), 0.0, 1.0)
        model = dataclasses.replace(model, guards=(*model.guards, extra))
    rng = np.random.default_rng(11)
    B = 600
    src, f, Cf = guard_cases(model, B, rng)
    got, want = both(lambda: guard_matrix(model, src, f, Cf, 0.7))
    close(got, want, 1e-12)
    assert np.mean(1.0 - want[np.arange(B), src] > 1e-3) > 0.25  # rows that switch, not only the stay
    tables = [t for t in model.guard_tables if t.src.size]  # the kernel leaves some to the reference
    left = []
    sources = [src] if model.guards else [model.lateral_index[src], model.vertical_index[src]]
    for t, sub in zip(tables, sources, strict=True):
        p = np.empty((B, t.src.size))
        kernels.guard_probabilities(sub, f, Cf, t.src, t.rows, t.L, t.mu, t.Sigma, t.angle, t.a, t.b, p)
        left.append(np.isnan(p).sum())
    assert sum(left) > 0


def test_bivariate_normal_cdf_quadrature_against_owens_t():
    """The kernel's bivariate normal CDF (Plackett's identity by Gauss-Legendre quadrature) against
    the reference's Owen's T form, on the correlations it takes (|rho| < RHO_MAX)."""
    from shepf_ros.core.kernels.guards import RHO_MAX, _bvn_cdf
    from shepf_ros.core.transitions import bivariate_normal_cdf

    rng = np.random.default_rng(12)
    h, k = rng.normal(0.0, 2.0, (2, 3000))
    rho = rng.uniform(-RHO_MAX, RHO_MAX, 3000)
    h[:50], k[50:100], rho[100:150] = 0.0, 0.0, 0.0
    got = np.array([_bvn_cdf(a, b, r) for a, b, r in zip(h, k, rho, strict=True)])
    np.testing.assert_allclose(got, bivariate_normal_cdf(h, k, rho), rtol=0, atol=1e-14)
