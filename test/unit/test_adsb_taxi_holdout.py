"""The shared CDG flight on the ground: its taxi and the start of its take-off roll (frames up to
980 s: every surface position), every 5th decoded position held out, the tracker's defaults.

Oracle: the positions rs1090 decoded (the file's own fields), and the straight line in time
between the neighbouring positions sent. On the surface the positions are 0.4 m precise and
come at 2 Hz while the aircraft moves: the line's home ground (the track beats it in the air,
``benchmarks/results/adsb_live.md``), which the smoothed track should come close to.
"""
import numpy as np
from adsb_data import CDG, rows

from shepf_ros.core.geodesy import Datum, geodetic_to_ned, model_ned_to_geodetic
from shepf_ros.evaluation.holdout import interpolate_track, straight_line
from shepf_ros.io.adsb.frames import Frame
from shepf_ros.io.adsb.params import AdsbParams
from shepf_ros.io.adsb.tracker import AdsbTracker
from shepf_ros.io.replay.smoothing import smoothed_track

GROUND_END_S = 980.0  # [s] after the first frame: the wheels leave the runway at ~971 s
SURFACE = "06"  # BDS 0,6: surface position


def _split(frames):
    """(frames to send, held-out position rows): every 5th decoded position, with its repeats
    (the same frame again within 0.1 s), is not sent."""
    send, held, k, last = [], [], 0, (None, -np.inf)
    for row in frames:
        if "latitude" in row:
            if row["frame"] == last[0] and row["timestamp"] - last[1] < 0.1:
                continue
            k += 1
            if k % 5 == 0:
                held.append(row)
                last = (row["frame"], row["timestamp"])
                continue
        send.append(row)
    return send, held


def _ne(positions, datum):
    lat = np.array([r["latitude"] for r in positions])
    lon = np.array([r["longitude"] for r in positions])
    n, e, _ = geodetic_to_ned(lat, lon, np.full(lat.size, datum.h_m), datum)
    return np.column_stack([n, e])


def test_the_smoothed_taxi_matches_the_line_and_the_roll_is_followed():
    """Measured (surface held-out positions, smoother / line): median 0.615 / 0.580 m (1.06x);
    1 of 259 more than 20 m off (45 m: the roll starts in the 5 s between two stationary
    positions, where no input says it moved). Guards, each failed before its change:
    - within 8 % of the line: 0.645 m (1.11x) before a velocity from the fixes said its lag (half
      its window: the taxi's slow, sharp turns refused fixes);
    - at most one more than 20 m off: the roll's next held-out position was 60 m off too before
      the tracker restarted after 3 refused fixes in a row (5: 2.5 s behind the roll)."""
    frames = [r for r in rows() if r["timestamp"] - rows()[0]["timestamp"] <= GROUND_END_S]
    send, held = _split(frames)
    tracker = AdsbTracker(AdsbParams(receiver=list(CDG), clock_resync_s=0.0), smooth=True)
    for r in send:
        tracker.process(Frame(r["timestamp"], r["frame"]))
    tracker.finish()
    datum = Datum(*CDG)
    track_t, track_ne = [], []
    for tr in [*tracker.ended, *tracker.tracks.values()]:
        st = smoothed_track(tr.recorder)
        for est in st.steps():
            lat, lon, _ = model_ned_to_geodetic(*est.x[:3], datum, tracker.model.projection)  # map_ned
            track_t.append(est.t)
            track_ne.append(_ne([{"latitude": float(lat), "longitude": float(lon)}], datum)[0])
    order = np.argsort(track_t)
    track_t, track_ne = np.asarray(track_t)[order], np.asarray(track_ne)[order]
    surface = [r for r in held if r.get("bds") == SURFACE]
    t_q = np.array([r["timestamp"] for r in surface])
    sent = [r for r in send if "latitude" in r]
    smoothed = interpolate_track(track_t, track_ne, t_q, max_gap_s=5.0)
    line = straight_line(np.array([r["timestamp"] for r in sent]), _ne(sent, datum), t_q)
    truth = _ne(surface, datum)
    ok = np.isfinite(smoothed).all(axis=1) & np.isfinite(line).all(axis=1)
    err_s = np.hypot(*(smoothed[ok] - truth[ok]).T)
    err_l = np.hypot(*(line[ok] - truth[ok]).T)
    assert ok.sum() >= 240, ok.sum()
    assert np.median(err_s) <= 1.08 * np.median(err_l), (np.median(err_s), np.median(err_l))
    assert (err_s > 20.0).sum() <= 1, np.sort(err_s)[-4:]
