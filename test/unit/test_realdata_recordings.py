"""The real recordings of ``../shared/realdata`` replayed with the defaults a user gets.

The recordings live beside the repository (their licences and traps are in their READMEs), so
these tests skip where that folder is absent (set ``SHEPF_REALDATA`` to point at it). The
3.5-hour ADS-B calibration flight is left to ``benchmarks/realdata.py`` (minutes to replay).
Bounds: the PX4 EKF2 reference (median horizontal 0.21 m from the raw GNSS; the estimate must
stay within 3x that, and below it with PX4's GPS delay set) and its height (issue 9: within 1.5
m, the baro bias learned); the ADS-B fixes (15 m noise): the estimate follows them (the
helicopter's: median within 2 sigma; the noisy take-off's are noisier than they say, 33 m median
today) and is smoother (the helicopter's; the take-off's restarts make its track as rough as its
fixes today). What counts first is how well the track predicts fixes it was not given (issue
16's held-out protocol): against the straight line between the neighbouring fixes.
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from shepf_ros.core.geodesy import Datum, geodetic_to_ned
from shepf_ros.io.replay import cli

REALDATA = Path(os.environ.get("SHEPF_REALDATA", Path(__file__).parents[3] / "shared" / "realdata"))
pytestmark = pytest.mark.skipif(not REALDATA.is_dir(), reason=f"no real recordings at {REALDATA}")


def replay(bag: Path, out: Path):
    status = cli.main([str(bag), "--out", str(out), "--no-progress"])
    summary = json.loads((out / "summary.json").read_text())
    rows = list(csv.DictReader((out / "estimates.csv").open()))
    est = {k: np.array([float(r[k]) for r in rows]) for k in ("t_s", "n_m", "e_m", "d_m")}
    return status, summary, est


def coverage(t_est, t_inputs, gap_s=30.0):
    """Share of the seconds with input data (no input gap over ``gap_s``) that have an estimate."""
    grid = np.arange(t_inputs[0], t_inputs[-1], 1.0)
    gaps = np.diff(t_inputs)
    in_gap = np.zeros(grid.size, bool)
    for i in np.flatnonzero(gaps > gap_s):
        in_gap |= (grid > t_inputs[i]) & (grid < t_inputs[i + 1])
    near = np.abs(t_est[np.clip(np.searchsorted(t_est, grid), 0, t_est.size - 1)] - grid) <= 1.0
    return float(np.mean(near[~in_gap]))


def to_ekf2(datum, t, n, e, d):
    """Horizontal and vertical distances [m] of a track (stamps t, n, e, d in ``datum``'s NED) to
    the PX4 log's EKF2 positions at their stamps inside the track, and the EKF2 stamps."""
    ekf = np.genfromtxt(REALDATA / "px4_ulog_15864" / "ekf2_global_position.csv", delimiter=",", names=True)
    en, ee, ed = geodetic_to_ned(ekf["lat"], ekf["lon"], ekf["alt"], datum)
    inside = (ekf["t"] >= t[0]) & (ekf["t"] <= t[-1])
    te = ekf["t"][inside]
    d_h = np.hypot(np.interp(te, t, n) - en[inside], np.interp(te, t, e) - ee[inside])
    return d_h, np.abs(np.interp(te, t, d) - ed[inside]), ekf["t"]


def test_px4_flight_is_as_close_to_ekf2_as_the_gnss_and_learns_the_baro_bias(tmp_path):
    path = REALDATA / "px4_ulog_15864"
    status, s, est = replay(path / "bag", tmp_path / "o")
    assert status == 0 and not s["restarts"]
    d_h, d_v, ekf_t = to_ekf2(Datum(*s["datum"]), est["t_s"], est["n_m"], est["e_m"], est["d_m"])
    assert np.median(d_h) < 3 * 0.21 and np.median(d_v) < 1.5, (np.median(d_h), np.median(d_v))
    assert coverage(est["t_s"], ekf_t) >= 0.95


@pytest.mark.parametrize("name", ["rega_helicopter_zurich", "noisy_takeoff"])
def test_adsb_flights_follow_their_fixes_smoother_than_them(tmp_path, name):
    status, s, est = replay(REALDATA / "adsb_opensky" / name, tmp_path / "o")
    assert status == 0 and s["estimates"] > 0 and math.isfinite(s["truth"]["fix_follow_rms_m"])
    rows, last = [], None  # a repeated position is a receiver's forward fill (stale): left out
    for r in csv.DictReader((REALDATA / "adsb_opensky" / f"{name}.csv").open()):
        if (r["latitude"], r["longitude"]) != last:
            rows.append(r)
        last = (r["latitude"], r["longitude"])
    t = np.array([float(r["t"]) for r in rows])
    datum = Datum(*s["datum"])
    fn, fe, _ = geodetic_to_ned(np.array([float(r["latitude"]) for r in rows]),
                                np.array([float(r["longitude"]) for r in rows]), np.full(t.size, datum.h_m),
                                datum)
    span = (t >= est["t_s"][0]) & (t <= est["t_s"][-1])
    dist = np.hypot(np.interp(t[span], est["t_s"], est["n_m"]) - fn[span],
                    np.interp(t[span], est["t_s"], est["e_m"]) - fe[span])
    if name == "rega_helicopter_zurich":  # noisy_takeoff's positions are noisier than their 15 m
        assert np.median(dist) < 30.0, np.median(dist)  # 2 sigma of the fixes' 15 m
    eh = np.column_stack([np.interp(t[span], est["t_s"], est["n_m"]),
                          np.interp(t[span], est["t_s"], est["e_m"])])
    fh = np.column_stack([fn[span], fe[span]])
    rough = [float(np.sqrt(np.mean(np.sum(np.diff(p, 2, axis=0) ** 2, axis=1)))) for p in (eh, fh)]
    if name == "rega_helicopter_zurich":  # the take-off's restarts (track losses) jump: not yet
        assert rough[0] < rough[1], rough  # smoothness is secondary: a smooth track can be wrong
    assert coverage(est["t_s"], t) >= 0.80


def recording_samples(path: Path, params) -> tuple[list, object]:
    """The input samples of a recording (its truth left out), as the replay reads them, and
    ``params`` as a replay without a parameter file uses them there (its grid)."""
    from shepf_ros.io.replay.sources import open_source, recording_defaults

    source = open_source(path, params, {})
    try:
        samples = [ev.sample for ev in source.events() if ev.sample is not None and ev.role != "truth"]
        return samples, recording_defaults(params, source)
    finally:
        source.close()


def adsb_bag_holdout_stats(name: str) -> dict:
    """Issue 16's every-5th-fix statistics (``HoldoutResult.stats``) of a shared ADS-B bag, defaults."""
    from shepf_ros.estimation.model_and_datum import load_configured_model
    from shepf_ros.estimation.params import EstimatorParams
    from shepf_ros.evaluation.protocol import run_holdout

    params = EstimatorParams.from_yaml(EstimatorParams.default_yaml_path())
    samples, params = recording_samples(REALDATA / "adsb_opensky" / name, params)
    assert params.rate_hz == 2.0  # 1 Hz inputs: a 2 Hz grid
    return run_holdout(samples, params, load_configured_model(params), "every5").stats()


def test_rega_helicopter_predicts_held_out_fixes_about_as_well_as_the_straight_line():
    """Every 5th fix held out, defaults (a 2 Hz grid). Measured at this commit (median filter /
    smoother / line): 4.2 / 3.9 / 3.8 m (4.2 / 4.0 on the 10 Hz grid); before the timing noise
    and the VB floor the filter was 8.0 m against the line's 4.3 (1.9x). Issue 16's targets
    (smoother <= 0.9x, filter <= 1.0x) are not met yet on this flight; this guards what is:
    within 10 % (smoother) and 25 % (filter)."""
    s = adsb_bag_holdout_stats("rega_helicopter_zurich")
    assert s["line"]["count"] >= 60
    assert s["smoother"]["median"] <= 1.1 * s["line"]["median"], s
    assert s["filter"]["median"] <= 1.25 * s["line"]["median"], s
    assert s["smoother"]["rms"] <= 3 * s["smoother"]["median"], s


def test_noisy_takeoff_bag_predicts_held_out_fixes_no_worse_than_the_straight_line():
    """Every 5th fix held out, defaults, on the forward-filled take-off (positions repeated for
    seconds), a 2 Hz grid. Measured at this commit (median filter / smoother / line): 11.6 / 12.3 /
    12.1 m (11.9 / 12.6 on the 10 Hz grid).
    The smoother was 13.6 m while the protocol left a held-out fix's repeats in the replay (the
    first of them then a new, stale fix: decisions E17). Guards: the filter within 5 % of the
    line, the smoother within 10 % (issue 16's 0.9x is not met on this flight)."""
    s = adsb_bag_holdout_stats("noisy_takeoff")
    assert s["line"]["count"] >= 80
    assert s["filter"]["median"] <= 1.05 * s["line"]["median"], s
    assert s["smoother"]["median"] <= 1.10 * s["line"]["median"], s


SWISS_FLIGHTS = 10


def swiss_flights(count: int) -> list[list]:
    """Samples of ``count`` flights (>= 30 rows) spread over the Swiss day, read as a user's
    ``shepf-replay TABLE`` reads them."""
    from shepf_ros.io.tables.flights import split_flights
    from shepf_ros.io.tables.reading import read_table
    from shepf_ros.io.tables.samples import flight_samples

    table = read_table(REALDATA / "adsb_opensky" / "switzerland_2018-08-01.parquet")
    flights = [f for f in split_flights(table)
               if len(f.rows) >= 30]
    return [flight_samples(f.rows)[0] for f in flights[::len(flights) // count][:count]]


def test_swiss_day_flights_beat_the_straight_line_on_held_out_fixes():
    """Ten flights of the Swiss day (10 s rows), every 5th fix held out, the table defaults,
    pooled (~230 fixes): issue 16's targets, filter <= 1.0x and smoother <= 0.9x the line.
    Measured at this commit (filter / smoother / line median): 39.4 / 32.3 / 40.3 m (0.98x /
    0.80x); 41.4 / 34.5 m (1.03x / 0.86x) before the white part of the fixes' age went to the
    fix's along-track row (M9), so the filter's bound fails there; 47.5 / 41.9 m (1.18x / 1.04x)
    before the Gauss-Markov fix age (M7), the velocity noise's median (C17) and the row's own
    velocity (E16)."""
    from shepf_ros.estimation.model_and_datum import load_configured_model
    from shepf_ros.estimation.params import EstimatorParams
    from shepf_ros.evaluation.protocol import run_holdout
    from shepf_ros.io.tables.run import table_defaults

    params = table_defaults(EstimatorParams.from_yaml(EstimatorParams.default_yaml_path()))
    model = load_configured_model(params)
    d = {k: [] for k in ("filter", "smoother", "line")}
    for samples in swiss_flights(SWISS_FLIGHTS):
        r = run_holdout(samples, params, model, "every5")
        for k in d:
            d[k].append(np.hypot(*(r.predictions[k] - r.fixes_ne).T))
    med = {k: float(np.median(np.concatenate(v))) for k, v in d.items()}
    assert sum(x.size for x in d["line"]) >= 150
    assert med["filter"] <= 1.0 * med["line"], med
    assert med["smoother"] <= 0.90 * med["line"], med


def test_px4_with_its_gps_delay_is_closer_to_ekf2_than_its_gnss_and_beats_the_line_held_out():
    """The PX4 log as a PX4 user sets it up (``fix_delay_s`` = ``velocity_delay_s`` = 0.11 s,
    EKF2_GPS_DELAY's default): the track's median horizontal distance to EKF2 below the raw
    GNSS's own (both at EKF2's positions; measured 0.13 against 0.21 m), and every 5th GNSS fix
    held out, the smoother predicts them better than the straight line between the neighbouring
    fixes (measured 0.70x) and the filter within 1.6x of it (1.37x)."""
    from dataclasses import replace

    from shepf_ros.estimation.model_and_datum import load_configured_model
    from shepf_ros.estimation.params import EstimatorParams
    from shepf_ros.evaluation.protocol import run_holdout
    from shepf_ros.io.replay.run import FilterPass

    path = REALDATA / "px4_ulog_15864"
    params = replace(EstimatorParams.from_yaml(EstimatorParams.default_yaml_path()), fix_delay_s=0.11,
                     velocity_delay_s=0.11)
    model = load_configured_model(params)
    samples, params = recording_samples(path / "bag", params)
    assert params.rate_hz == 10.0  # a 20 Hz IMU: the parameter file's grid
    replay = FilterPass(params, model, False)
    track = np.array([(e.t, *e.x[:3]) for e in replay.estimates(samples)])  # (T, 4) t, n, e, d
    datum = replay.pipeline.datum
    d_est, _, _ = to_ekf2(datum, *track.T)
    ekf = np.genfromtxt(path / "ekf2_global_position.csv", delimiter=",", names=True)
    gnss = np.genfromtxt(path / "gnss.csv", delimiter=",", names=True)
    en, ee, _ = geodetic_to_ned(ekf["lat"], ekf["lon"], ekf["alt"], datum)
    gn, ge, _ = geodetic_to_ned(gnss["lat"], gnss["lon"], gnss["alt"], datum)
    d_raw = np.hypot(gn - np.interp(gnss["t"], ekf["t"], en), ge - np.interp(gnss["t"], ekf["t"], ee))
    assert np.median(d_est) < np.median(d_raw), (np.median(d_est), np.median(d_raw))
    s = run_holdout(samples, params, model, "every5", smooth=True).stats()
    assert s["line"]["count"] >= 15
    assert s["smoother"]["median"] < s["line"]["median"], s
    assert s["filter"]["median"] <= 1.6 * s["line"]["median"], s


def test_toulouse_rows_with_their_track_read_as_signed_bytes_keep_the_track():
    """The Toulouse calibration flight as a table, its first 1,500 s (5 s rows), every 5th fix
    held out, the table defaults. Its track column is a signed byte (io/tables/track_byte.py):
    read back, the velocity is the aircraft's, not the fixes'. 40 % of its rows are interpolated
    linearly between sparser positions, where the line is exact by construction, so the product
    is measured on the held-out fixes the line misses by 5 cm and 1/1000 of its span or more.
    Measured at this commit (filter / smoother / line median there): 102.9 / 103.8 / 94.5 m,
    6 restarts; with the column as it stands 136.7 / 128.4 / 94.5 m, 28 restarts. Guards: the
    smoother within 1.2x the line there (1.36x before) and at most 12 restarts."""
    from shepf_ros.estimation.model_and_datum import load_configured_model
    from shepf_ros.estimation.params import EstimatorParams
    from shepf_ros.evaluation.protocol import run_holdout
    from shepf_ros.io.tables.flights import split_flights
    from shepf_ros.io.tables.reading import read_table
    from shepf_ros.io.tables.run import table_defaults
    from shepf_ros.io.tables.samples import flight_samples

    params = table_defaults(EstimatorParams.from_yaml(EstimatorParams.default_yaml_path()))
    (flight,) = split_flights(read_table(REALDATA / "adsb_opensky" / "toulouse_vor_calibration.csv"))
    samples, counts = flight_samples(flight.rows)
    assert counts["track_signed_byte"] == len(flight.rows)
    t0 = min(s.stamp for s in samples)
    r = run_holdout([s for s in samples if s.stamp - t0 < 1500.0], params, load_configured_model(params),
                    "every5")
    d = {k: np.hypot(*(p - r.fixes_ne).T) for k, p in r.predictions.items()}
    off = d["line"] >= np.minimum(0.05, 1e-3 * r.line_span)  # the fixes the line misses: measured
    assert off.sum() >= 30 and (~off).sum() >= 15  # and many it does: interpolated rows
    medians = {k: float(np.median(v[off])) for k, v in d.items()}
    assert medians["smoother"] <= 1.2 * medians["line"], medians
    assert sum(r.restarts.values()) <= 12, r.restarts
