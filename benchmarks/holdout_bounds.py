"""What the data allow: simple predictors of the held-out fixes, beside the straight line.

    python benchmarks/holdout_bounds.py [--realdata ../shared/realdata] [--swiss 20] [--out FILE]

``realdata_holdout.py`` scores the product's filter and smoother against the straight line
between the neighbouring kept fixes. This script asks how far any predictor built from the same
inputs can go, with no filter at all, on the same held-out fixes (every 5th measured fix, the
product's :mod:`shepf_ros.evaluation` protocol, positions compared as latitude / longitude):

* ``line``: the straight line in time between the kept fixes before and after (the baseline);
* ``dead reckoning``: the kept fix before, moved by the integral of the reported ground velocity
  (the causal predictor a filter approaches when it trusts its last fix);
* ``two-sided``: the kept fixes before and after, each dead-reckoned to the stamp, weighted as the
  line weights them (the line corrected by the velocity).

Ratios are of medians, to the line's. Dead reckoning is the causal reference: a filter beats it
only by averaging fixes, which pays where their errors are white against the velocity's
(10 s rows) and little where the fixes' errors persist over the seconds between them (1 Hz).
``two-sided`` is what a smoother reaches without averaging.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from realdata_holdout import ADSB_BAGS, _params_and_model, bag_samples, table_flights  # noqa: E402

GRID_S = 0.05  # [s] integration step of the velocity


def predictors(samples: list) -> dict[str, np.ndarray]:
    """Horizontal distances (Q,) [m] of each predictor to the held-out fixes of ``samples``."""
    from shepf_ros.core.geodesy import Datum, rotate_local_ned_to_datum
    from shepf_ros.estimation.samples import VelocitySample
    from shepf_ros.evaluation.protocol import held_out_mask, measured_fixes
    from shepf_ros.io.replay.outputs import horizontal_ne

    samples = sorted(samples, key=lambda s: s.stamp)
    fix_idx = measured_fixes(samples)
    _, held = held_out_mask(samples, "every5", fix_idx)
    fixes = [samples[i] for i in fix_idx]
    lat, lon = np.array([f.lat_deg for f in fixes]), np.array([f.lon_deg for f in fixes])
    datum = Datum(float(lat[0]), float(lon[0]), 0.0)
    t = np.array([f.stamp for f in fixes])
    z = np.column_stack(horizontal_ne(lat, lon, datum, "tangent_plane"))  # (K, 2)
    vel = [s for s in samples if isinstance(s, VelocitySample)]
    tv = np.array([s.stamp for s in vel])
    j = np.clip(np.searchsorted(t, tv), 0, t.size - 1)  # the velocity's axes at a fix near it
    v = rotate_local_ned_to_datum(np.array([s.v_ned for s in vel]), lat[j], lon[j], datum)[:, :2]
    grid = np.arange(min(t[0], tv[0]) - 1.0, max(t[-1], tv[-1]) + 1.0, GRID_S)
    cum = np.column_stack([np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1])) * GRID_S])
                           for a in (np.interp(grid, tv, v[:, 0]), np.interp(grid, tv, v[:, 1]))])

    def integral(ta, tb):  # (Q,), (Q,) -> (Q, 2): the velocity's displacement from ta to tb
        return np.column_stack([np.interp(tb, grid, cum[:, c]) - np.interp(ta, grid, cum[:, c])
                                for c in range(2)])

    is_held = held[fix_idx]
    kept = np.flatnonzero(~is_held)
    q = np.flatnonzero(is_held)
    after = np.searchsorted(kept, q)  # the kept fix after each held-out one
    ok = (after >= 1) & (after < kept.size)
    q, after = q[ok], after[ok]
    a, b = kept[after - 1], kept[after]
    w = ((t[q] - t[a]) / (t[b] - t[a]))[:, None]
    line = (1 - w) * z[a] + w * z[b]
    forward = z[a] + integral(t[a], t[q])
    backward = z[b] - integral(t[q], t[b])
    out = {"line": line, "dead reckoning": forward, "two-sided": (1 - w) * forward + w * backward}
    return {k: np.hypot(*(p - z[q]).T) for k, p in out.items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--realdata", type=Path, default=HERE.parent.parent / "shared" / "realdata")
    p.add_argument("--swiss", type=int, default=20, help="flights of the Swiss day (10 s rows)")
    p.add_argument("--out", type=Path, help="also write the table here")
    args = p.parse_args(argv)
    rd = args.realdata / "adsb_opensky"
    if not rd.is_dir():
        p.error(f"--realdata {args.realdata}: no adsb_opensky directory")
    params, _ = _params_and_model()
    cases = []
    for name in ADSB_BAGS:
        if name == "toulouse_vor_calibration":
            continue  # its track field is wrong in the source (README): no velocity to integrate
        cases.append((f"{name} (bag)", lambda n=name: bag_samples(rd / n, params)))
        cases.append((f"{name} (table)", lambda n=name: table_flights(rd / f"{n}.csv", min_rows=2)[0][1]))
    swiss = table_flights(rd / "switzerland_2018-08-01.parquet", args.swiss) if args.swiss else []
    names = ("line", "dead reckoning", "two-sided")
    lines = ["| recording | held-out fixes | " + " | ".join(f"{n} median [m]" for n in names)
             + " | " + " | ".join(f"{n} / line" for n in names[1:]) + " |",
             "|---|---|" + "---|" * (2 * len(names) - 1)]

    def row(label, d):
        med = {k: float(np.median(v)) for k, v in d.items()}
        lines.append(f"| {label} | {d['line'].size} | " + " | ".join(f"{med[n]:.1f}" for n in names)
                     + " | " + " | ".join(f"{med[n] / med['line']:.2f}" for n in names[1:]) + " |")

    for label, get in cases:
        row(label, predictors(get()))
    if swiss:
        pooled = [predictors(samples) for _, samples, _ in swiss]
        row(f"swiss day, {len(swiss)} flights (pooled)",
            {n: np.concatenate([d[n] for d in pooled]) for n in names})
    text = "\n".join(lines)
    print(text)
    if args.out:
        title = (f"# Held-out fixes, no filter (`benchmarks/holdout_bounds.py --swiss {args.swiss}`)\n\n"
                 "Every 5th measured fix held out; median horizontal distances; the script's docstring\n"
                 "says what each predictor is.\n\n")
        args.out.write_text(title + text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
