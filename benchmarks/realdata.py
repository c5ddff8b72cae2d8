"""Real recordings with the defaults a user gets: coverage, restarts, and how the track compares.

    python benchmarks/realdata.py [--realdata ../shared/realdata] [--out DIR] [--only NAME]

Each recording under ``--realdata`` (its README names the source and the traps) is replayed by
``shepf-replay`` with no flag but ``--out``: the packaged parameter file and the default model.
Printed, one table:

* every recording: duration, estimates over the time span after the first fix (coverage, %),
  filter restarts with their reasons, speed (x real time);
* PX4 (``px4_ulog_15864``): median horizontal distance estimate -> EKF2 at the EKF2 stamps,
  against raw GNSS -> EKF2 at the GNSS stamps; median |height - EKF2 height|;
* ADS-B (``adsb_opensky/*``): MAP mode agreement with the data (turning when the CSV's track
  rate exceeds 1 deg/s, climbing / descending when its vertical rate exceeds 300 ft/min), the
  RMS second difference of the estimated track against that of the fixes (smoothness, on the
  fix times), and the lag [s] minimising the RMS distance between the estimate and the fixes;
* robot_localization ``test1.bag``: RMS horizontal distance estimate - fixes (ground-vehicle model).

``--smooth`` replays with ``--smooth`` too and adds, for PX4, the same distances of the smoothed
track (the ``smoothed_*`` columns) and the replay's peak memory.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from shepf_ros.core.geodesy import Datum, geodetic_to_ned
from shepf_ros.io.replay.outputs import horizontal_ne

HERE = Path(__file__).resolve().parent
FT = 0.3048
TURN_DEG_S = 1.0
VERTICAL_MPS = 300 * FT / 60.0  # 300 ft/min
PX4_GPS_DELAY_S = 0.11  # PX4's EKF2_GPS_DELAY default [s]: the fix is that much older than its stamp


def replay(bag: Path, out: Path, extra: list[str]) -> dict:
    cmd = [str(Path(sys.executable).with_name("shepf-replay")), str(bag), "--out", str(out), "--force",
           "--no-progress", *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    summary["exit"] = proc.returncode
    summary["stderr"] = proc.stderr.strip().splitlines()[-1:] if proc.returncode else []
    return summary


def estimates(out: Path) -> dict[str, np.ndarray]:
    rows = list(csv.DictReader((out / "estimates.csv").open()))
    cols = {k: np.array([r[k] for r in rows]) for k in rows[0]} if rows else {}
    text = ("map_mode", "source", "smoothed_map_mode")
    return {k: (np.where(v == "", "nan", v).astype(float) if k not in text else v) for k, v in cols.items()}


def coverage(est: dict, first_fix_t: float, last_t: float, period: float = 1.0) -> float:
    """Share of the span [first fix, last sample] with an estimate within ``period`` s."""
    t = est["t_s"]
    grid = np.arange(first_fix_t, last_t, period)
    if not grid.size or not t.size:
        return 0.0
    i = np.clip(np.searchsorted(t, grid), 0, t.size - 1)
    near = np.minimum(np.abs(t[i] - grid), np.abs(t[np.maximum(i - 1, 0)] - grid))
    return float(np.mean(near <= period))


def horizontal_at(est: dict, t: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, est["t_s"], est["n_m"]), np.interp(t, est["t_s"], est["e_m"])])


def px4_row(path: Path, out: Path, s: dict, smoothed: bool = False) -> dict:
    est = estimates(out)
    if smoothed:  # the smoothed columns in place of the filtered ones
        est = {**est, **{k: est[f"smoothed_{k}"] for k in ("n_m", "e_m", "d_m")}}
    datum = Datum(*s["datum"])
    ekf = np.genfromtxt(path / "ekf2_global_position.csv", delimiter=",", names=True)
    gnss = np.genfromtxt(path / "gnss.csv", delimiter=",", names=True)
    en, ee, ed = geodetic_to_ned(ekf["lat"], ekf["lon"], ekf["alt"], datum)
    gn, ge, _ = geodetic_to_ned(gnss["lat"], gnss["lon"], gnss["alt"], datum)
    inside = (ekf["t"] >= est["t_s"][0]) & (ekf["t"] <= est["t_s"][-1])
    est_h = horizontal_at(est, ekf["t"][inside])
    d_est = np.hypot(est_h[:, 0] - en[inside], est_h[:, 1] - ee[inside])
    ekf_at_gnss = np.column_stack([np.interp(gnss["t"], ekf["t"], en),
                                   np.interp(gnss["t"], ekf["t"], ee)])
    d_raw = np.hypot(gn - ekf_at_gnss[:, 0], ge - ekf_at_gnss[:, 1])
    d_est_d = np.abs(np.interp(ekf["t"][inside], est["t_s"], est["d_m"]) - ed[inside])
    what = "smoothed" if smoothed else "estimate"
    return {f"px4 median horizontal to EKF2 (m): {what} / raw GNSS":
            f"{np.median(d_est):.2f} / {np.median(d_raw):.2f}",
            f"px4 median height to EKF2 (m): {what}": f"{np.median(d_est_d):.2f}"}


def adsb_row(csv_path: Path, out: Path, s: dict) -> dict:
    est = estimates(out)
    datum = Datum(*s["datum"])
    # estimates and fixes compared as latitude / longitude, both put at the datum's height (the
    # fixes have no height; an estimate's own n, e at altitude differ by h * distance / R)
    hn, he = horizontal_ne(est["latitude"], est["longitude"], datum, "tangent_plane")
    est = {**est, "n_m": hn, "e_m": he}
    rows = [r for r in csv.DictReader(csv_path.open()) if r.get("latitude") and r.get("longitude")]
    t = np.array([float(r["t"]) for r in rows])
    order = np.argsort(t)
    rows, t = [rows[i] for i in order], t[order]
    lat = np.array([float(r["latitude"]) for r in rows])
    lon = np.array([float(r["longitude"]) for r in rows])
    fn, fe = horizontal_ne(lat, lon, datum, "tangent_plane")
    track = np.array([float(r["track"]) if r.get("track") else np.nan for r in rows])
    vrate = np.array([float(r["vertical_rate"]) * FT / 60.0 if r.get("vertical_rate") else np.nan
                      for r in rows])
    ok = np.isfinite(track)
    rate = np.full(t.size, np.nan)
    tt, tr = t[ok], np.degrees(np.unwrap(np.radians(track[ok])))
    if tt.size > 2:
        rate[ok] = np.gradient(tr, tt)
    # MAP mode agreement on the CSV rows within the estimates' span
    inside = (t >= est["t_s"][0]) & (t <= est["t_s"][-1]) & np.isfinite(rate) & np.isfinite(vrate)
    idx = np.clip(np.searchsorted(est["t_s"], t[inside]), 0, est["t_s"].size - 1)
    modes = est["map_mode"][idx]
    turning = np.array(["TURN" in m for m in modes])
    climbing = np.array(["CLIMB" in m for m in modes])
    descending = np.array(["DESCENT" in m for m in modes])
    want_turn = np.abs(rate[inside]) > TURN_DEG_S
    want_climb, want_desc = vrate[inside] > VERTICAL_MPS, vrate[inside] < -VERTICAL_MPS
    agree = (turning == want_turn) & (climbing == want_climb) & (descending == want_desc)
    # smoothness on the fix times, and the lag
    span = (t >= est["t_s"][0]) & (t <= est["t_s"][-1])
    eh = horizontal_at(est, t[span])
    fh = np.column_stack([fn[span], fe[span]])

    def second_diff(p):
        return float(np.sqrt(np.mean(np.sum(np.diff(p, 2, axis=0) ** 2, axis=1))))

    lags = np.arange(-3.0, 3.01, 0.1)
    dist = [np.sqrt(np.mean(np.sum((horizontal_at(est, t[span] + lag) - fh) ** 2, axis=1))) for lag in lags]
    lateral = 100 * np.mean(turning == want_turn)
    vertical = 100 * np.mean((climbing == want_climb) & (descending == want_desc))
    return {"adsb MAP mode agreement %":
            f"{100 * agree.mean():.0f} (lateral {lateral:.0f}, vertical {vertical:.0f})",
            "adsb RMS 2nd difference (m): estimate / fixes": f"{second_diff(eh):.1f} / {second_diff(fh):.1f}",
            "adsb lag (s)": f"{lags[int(np.argmin(dist))]:+.1f}"}


def test1_row(out: Path, s: dict) -> dict:
    rms = s["truth"].get("fix_follow_rms_m", math.nan)
    return {"test1 RMS horizontal estimate - fixes (m)": f"{rms:.2f}"}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--realdata", type=Path, default=HERE.parent.parent / "shared" / "realdata")
    p.add_argument("--out", type=Path, default=Path("realdata_out"))
    p.add_argument("--only", help="run only the recordings whose name contains this")
    p.add_argument("--smooth", action="store_true", help="replay with --smooth; PX4: the smoothed track too")
    args = p.parse_args(argv)
    rd = args.realdata
    if not rd.is_dir():
        p.error(f"--realdata {rd}: no such directory")
    cases = []
    for name in ("toulouse_vor_calibration", "noisy_takeoff", "rega_helicopter_zurich"):
        cases.append((name, rd / "adsb_opensky" / name, [], "adsb", rd / "adsb_opensky" / f"{name}.csv"))
    cases.append(("px4_ulog_15864", rd / "px4_ulog_15864" / "bag", [], "px4", rd / "px4_ulog_15864"))
    # PX4 stamps a fix and the receiver's velocity when they are received (EKF2 fuses them
    # EKF2_GPS_DELAY, 0.11 s by default, earlier): what a PX4 user sets from the autopilot's
    # parameter, not a value fitted here
    delays = ["--fix_delay_s", str(PX4_GPS_DELAY_S), "--velocity_delay_s", str(PX4_GPS_DELAY_S)]
    cases.append((f"px4_ulog_15864, fix and velocity delay {PX4_GPS_DELAY_S} s",
                  rd / "px4_ulog_15864" / "bag", delays, "px4", rd / "px4_ulog_15864"))
    # the robot needs a model for a ground vehicle (the default is an aircraft's); its odometry is an
    # Odometry, not a TwistStamped: the velocity comes from the fixes, as a user would get it
    cases.append(("robot_localization test1", rd / "robot_localization_test1" / "test1.bag",
                  ["--model", "ground_vehicle"], "test1", None))
    table = []
    for name, bag, extra, kind, ref in cases:
        if args.only and args.only not in name:
            continue
        if not bag.exists():
            print(f"realdata: {bag} missing, skipped", file=sys.stderr)
            continue
        out = args.out / name.replace(" ", "_")
        print(f"realdata: {name} ...", file=sys.stderr, flush=True)
        s = replay(bag, out, extra + (["--smooth"] if args.smooth else []))
        row = {"recording": name, "exit": s["exit"], "duration (s)": f"{s.get('duration_s', 0):.0f}"}
        if s.get("estimates"):
            est = estimates(out)
            first, last = s["span_s"]
            row["coverage %"] = f"{100 * coverage(est, first, last):.0f}"
            row["restarts"] = ", ".join(f"{k} {v}" for k, v in s.get("restarts", {}).items()) or "none"
            row["x real time"] = f"{s['speedup']:.0f}"
            if "smoothing" in s:
                row["peak memory (MB)"] = f"{s['smoothing']['peak_memory_mb']:.0f}"
            if kind == "px4":
                row.update(px4_row(ref, out, s))
                if args.smooth:
                    row.update(px4_row(ref, out, s, smoothed=True))
            elif kind == "adsb":
                row.update(adsb_row(ref, out, s))
            else:
                row.update(test1_row(out, s))
        else:
            row["error"] = " ".join(s["stderr"])
        table.append(row)
    keys = list(dict.fromkeys(k for r in table for k in r))
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in table:
        print("| " + " | ".join(str(r.get(k, "")) for k in keys) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
