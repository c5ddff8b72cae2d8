"""The replay's streaming metrics (io/replay/metrics.py, fix_follow.py, decimated.py) against the
batch reference functions, and the replay's memory: flat in the recording's length (issue 11: no
per-estimate lists)."""
from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from shepf_ros.core import geodesy
from shepf_ros.core.model_file import data_path, load_model
from shepf_ros.estimation.params import EstimatorParams
from shepf_ros.io.replay import decimated, fix_follow, metrics, outputs, run, sources
from shepf_ros.sim import record
from shepf_ros.sim.simulator import SimConfig, simulate_flight

MODES = ("HH_CH", "TN_CH", "HH_DT", "TN_DT")
TRUTH_DATUM = geodesy.Datum(29.3, 90.9, 3567.5)


def _streams(seed: int, n_truth: int = 400):
    """A truth track (10 Hz, a turn through north so psi wraps), modes, estimates around it
    (10 Hz, starting before and ending after the truth) and fixes (1 Hz), all in time order."""
    rng = np.random.default_rng(seed)
    tt = 100.0 + 0.1 * np.arange(n_truth) + rng.uniform(-0.02, 0.02, n_truth)
    psi = (5.5 + 0.004 * np.arange(n_truth)) % (2 * np.pi)
    n = np.cumsum(80.0 * np.cos(psi)) * 0.1
    e = np.cumsum(80.0 * np.sin(psi)) * 0.1
    d = -1500.0 + 0.3 * np.arange(n_truth)
    truth = np.column_stack([n, e, d, psi])
    mode_t = tt[::7] + 0.01
    mode_v = [MODES[i % 4] for i in range(len(mode_t))]
    et = np.arange(tt[0] - 1.3, tt[-1] + 1.0, 0.1)
    ex = np.column_stack([np.interp(et, tt, truth[:, i]) for i in range(3)]
                         + [np.interp(et, tt, np.unwrap(psi))]) + rng.normal(0, [3, 3, 5, 0.02], (len(et), 4))
    ex[:, 3] %= 2 * np.pi
    em = rng.integers(0, 4, len(et))
    ft = np.arange(tt[0] - 3.0, tt[-1] + 3.0, 1.0) + 0.05
    lat, lon, h = geodesy.ned_to_geodetic(np.interp(ft, tt, n) + rng.normal(0, 3, ft.size),
                                          np.interp(ft, tt, e) + rng.normal(0, 3, ft.size),
                                          np.interp(ft, tt, d), TRUTH_DATUM)
    return tt, truth, mode_t, mode_v, et, ex, em, np.column_stack([ft, lat, lon, h])


def _feed(tt, truth, mode_t, mode_v, et, ex, em, fixes, datum, projection, lag=0.35):
    """Interleave the streams as a replay does (an estimate comes ``lag`` s after its time)."""
    cmp = metrics.TruthComparison(MODES)
    follow = fix_follow.FixFollow()
    events = [(t, 0, i) for i, t in enumerate(tt)] + [(t, 1, i) for i, t in enumerate(mode_t)]
    events += [(t + lag, 2, i) for i, t in enumerate(et)] + [(t, 3, i) for i, t in enumerate(fixes[:, 0])]
    framed = False
    for clock, kind, i in sorted(events):
        cmp.advance(clock, clock)
        if kind == 0:
            cmp.add_pose(tt[i], truth[i])
        elif kind == 1:
            cmp.add_mode(mode_t[i], mode_v[i])
        elif kind == 3:
            follow.add_fix(*fixes[i])
        else:
            if not framed:
                framed = True
                cmp.set_frame(TRUTH_DATUM, datum, projection)

                def ne(lat, lon, h):
                    n, e, _ = outputs.to_model_ned(lat, lon, h, datum, projection)
                    return float(n), float(e)

                follow.to_ned = ne
            cmp.add_estimate(et[i], ex[i], em[i])
            follow.add_estimate(et[i], ex[i, 0], ex[i, 1])
    return cmp.result(), follow.result()


@pytest.mark.parametrize("projection, datum", [
    ("tangent_plane", TRUTH_DATUM),  # the recorded frame: no conversion
    ("great_circle", geodesy.Datum(29.31, 90.88, 3500.0)),  # converted, psi from the track
])
def test_online_metrics_equal_the_batch_reference(projection, datum):
    tt, truth, mode_t, mode_v, et, ex, em, fixes = _streams(3)
    online, follow = _feed(tt, truth, mode_t, mode_v, et, ex, em, fixes, datum, projection)
    tx = outputs.truth_in_model_frame(tt, truth, TRUTH_DATUM, datum, projection)
    ref = outputs.truth_metrics(et, ex, em, MODES, tt, tx, list(mode_t), mode_v)
    assert set(online) == set(ref) == {"compared", "rmse_n_m", "rmse_e_m", "rmse_d_m", "rmse_psi_deg",
                                       "mode_accuracy"}
    assert online["compared"] == ref["compared"]
    for key in ref:
        assert online[key] == pytest.approx(ref[key], rel=1e-12, abs=1e-12), key
    n, e, d = outputs.to_model_ned(fixes[:, 1], fixes[:, 2], fixes[:, 3], datum, projection)
    ref_follow = outputs.fix_follow_rms(et, ex, np.column_stack([fixes[:, 0], n, e, d]))
    assert follow == pytest.approx(ref_follow, rel=1e-12)


def test_online_metrics_edge_cases():
    """No truth overlap, a single truth sample, modes only after the estimates, NaN fixes."""
    tt, truth, mode_t, mode_v, et, ex, em, fixes = _streams(4, n_truth=50)
    late = [mode_t[-1] + 100.0]  # every estimate is before the first (only) mode sample
    online, _ = _feed(tt, truth, late, ["TN_DT"], et, ex, em, fixes, TRUTH_DATUM, "tangent_plane")
    ref = outputs.truth_metrics(et, ex, em, MODES, tt, truth, late, ["TN_DT"])
    assert online["mode_accuracy"] == pytest.approx(ref["mode_accuracy"], rel=1e-12)
    one, _ = _feed(tt[:1], truth[:1], [], [], et, ex, em, fixes, TRUTH_DATUM, "tangent_plane")
    assert one == {} == outputs.truth_metrics(et, ex, em, MODES, tt[:1], truth[:1], [], [])
    shifted = et + 1000.0
    none, _ = _feed(tt, truth, [], [], shifted, ex, em, fixes, TRUTH_DATUM, "tangent_plane")
    assert none == {}
    nan_fixes = fixes.copy()
    nan_fixes[5, 3] = math.nan  # no altitude (REP 145): the batch distance is NaN too
    _, follow = _feed(tt, truth, [], [], et, ex, em, nan_fixes, TRUTH_DATUM, "tangent_plane")
    assert math.isnan(follow)


def test_decimated_buffer_is_bounded_and_keeps_the_ends():
    buf = decimated.Decimated(capacity=16)
    for i in range(1000):
        buf.add((float(i),))
    a = buf.array(1)[:, 0]
    assert len(a) <= 17 and a[0] == 0.0 and a[-1] == 999.0
    assert np.all(np.diff(a[:-1]) == buf.stride)


def _replay_peak(tmp_path, bag, tag, traced=True):
    """(summary, peak traced memory [bytes], or None untraced) of a replay of ``bag``."""
    params = EstimatorParams.from_yaml(EstimatorParams.default_yaml_path())
    params.method = "sr_ukf"
    model = load_model(data_path("base_turn.yaml"))
    source = sources.open_source(bag, params, {})
    if traced:
        tracemalloc.start()
    try:
        result = run.replay(source, params, tmp_path / tag, progress=False, plot=False, model=model)
        peak = tracemalloc.get_traced_memory()[1] if traced else None
    finally:
        tracemalloc.stop()  # nothing when it was not tracing
    return result.summary, peak


def test_replay_memory_does_not_grow_with_the_length(tmp_path, monkeypatch):
    """Replays of 40 s and 160 s of the same flight: the Python memory traced at the peak may
    not grow with the number of estimates (the old per-estimate lists cost ~0.5 kB each, ~0.6 MB
    for the 1,200 more estimates here; a 1 kB-per-estimate list fails it at 1,241 / 1,271 / 1,326
    kB). The plot buffers are capped small for the test."""
    monkeypatch.setattr(decimated, "PLOT_ROWS", 64)
    flight = simulate_flight(SimConfig(), seed=2)
    bags = {}
    for length in (40.0, 160.0):
        bags[length] = tmp_path / f"sim{int(length)}"
        record.write_rosbag(flight, bags[length], duration_s=length)
    # imports, compiled kernels, typestore caches, and the interpreter's free lists: tuples freed by
    # a replay are kept for reuse (up to 2,000 per size), and tracemalloc counts them; warmed as far
    # as the long replay fills them, they do not count as its growth (the warm-up fills them as
    # well untraced, at a quarter of the traced replay's time)
    _replay_peak(tmp_path, bags[160.0], "warm", traced=False)
    # the allocator's and the free lists' state still moves a single pair's difference by up to
    # ~0.6 MB either way (measured at 109abd5 in one process: -25, 567, 114 kB), more so in an
    # xdist worker that ran other tests first; a leak grows every pair, so the least growth of
    # up to three pairs is what is tested (the first pair within the bound ends the search: the
    # least can only be smaller)
    bound, growths = 250_000, []  # [bytes]
    for k in range(3):
        short, peak_short = _replay_peak(tmp_path, bags[40.0], f"short{k}")
        long, peak_long = _replay_peak(tmp_path, bags[160.0], f"long{k}")
        growths.append(peak_long - peak_short)
        if growths[-1] < bound:
            break
    assert long["estimates"] - short["estimates"] > 1100
    assert long["truth"]["compared"] > 1300
    grown = [round(g / 1e3) for g in growths]
    assert min(growths) < bound, f"replay memory grew by {grown} kB with the length"


def test_modes_of_other_names_are_not_comparable_not_zero_percent():
    """A truth whose mode names are none of the model's (the demo replayed with another model):
    no agreement share (it would read 0 %) but ``modes_not_comparable``, in both the online and
    the batch metrics."""
    tt, truth, mode_t, mode_v, et, ex, em, fixes = _streams(5)
    other = ["CLIMB_" + name for name in mode_v]
    online, _ = _feed(tt, truth, mode_t, other, et, ex, em, fixes, TRUTH_DATUM, "tangent_plane")
    ref = outputs.truth_metrics(et, ex, em, MODES, tt, truth, list(mode_t), other)
    for m in (online, ref):
        assert "mode_accuracy" not in m and m["modes_not_comparable"] is True
    same, _ = _feed(tt, truth, mode_t, mode_v, et, ex, em, fixes, TRUTH_DATUM, "tangent_plane")
    assert "modes_not_comparable" not in same and 0.0 <= same["mode_accuracy"] <= 1.0
