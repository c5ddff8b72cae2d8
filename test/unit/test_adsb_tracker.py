"""One estimator per aircraft: interleaved aircraft give the tracks each gives alone, in one
shared NED frame at the receiver; silent aircraft are dropped; a first position decides the
datum when no receiver is configured."""
import sys
from pathlib import Path

import numpy as np
import pytest

from shepf_ros.core.geodesy import Datum, geodetic_to_ned, ned_to_geodetic
from shepf_ros.io.adsb.frames import Frame
from shepf_ros.io.adsb.params import AdsbParams
from shepf_ros.io.adsb.tracker import AdsbTracker

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsb_synthetic import FT, KT, position, straight_flight, velocity  # noqa: E402

RECEIVER = Datum(48.7, 2.3, 100.0)
T0 = 1.7e9
AIRCRAFT = {  # icao -> (start offset [s], start NED [m], velocity NED [m/s])
    0x4840D6: (0.0, (0.0, 0.0, -3000.0), (150.0, 50.0, 0.0)),
    0x3C6444: (0.3, (20e3, -5e3, -6000.0), (-100.0, 180.0, 5.0)),
    0x39AC47: (1.1, (-10e3, 30e3, -1500.0), (60.0, -60.0, -8.0)),
}


def _params(**kw) -> AdsbParams:
    return AdsbParams(receiver=[RECEIVER.lat_deg, RECEIVER.lon_deg, RECEIVER.h_m], particles=20, **kw)


def _frames(icao, duration=15.0):
    offset, start, v = AIRCRAFT[icao]
    rows = straight_flight(icao, RECEIVER, T0 + offset, duration, start_ned=start, v_ned=v,
                           callsign=f"T{icao % 1000}")
    return [Frame(r.stamp, r.hex) for r in rows]


def _run(frames, params):
    tracker = AdsbTracker(params)
    out = []
    for k, frame in enumerate(sorted(frames, key=lambda f: f.stamp)):
        out += tracker.process(frame)
        if k % 7 == 0:
            out += tracker.advance(frame.stamp)  # ticks at other times change nothing
    out += tracker.finish()
    return tracker, out


def _key(estimates):
    return [(e.t, e.x.tobytes(), e.P.tobytes(), np.asarray(e.mode_probabilities).tobytes())
            for e in estimates]


def test_interleaved_aircraft_give_the_tracks_each_gives_alone():
    params = _params()
    tracker, mixed = _run([f for icao in AIRCRAFT for f in _frames(icao)], params)
    assert len(tracker.tracks) == 3
    for icao in AIRCRAFT:
        name = f"{icao:06x}"
        _, alone = _run(_frames(icao), params)
        together = [te.estimate for te in mixed if te.icao24 == name]
        assert len(together) > 40 and _key(together) == _key([te.estimate for te in alone])
        assert tracker.tracks[name].callsign == f"T{icao % 1000}"
        # in the shared frame at the receiver, the track follows its truth
        offset, start, v = AIRCRAFT[icao]
        last = together[-1]
        truth = np.asarray(start) + np.asarray(v) * (last.t - T0 - offset)
        assert np.linalg.norm(last.x[:2] - truth[:2]) < 100.0


def test_silent_aircraft_are_dropped_and_start_a_new_track():
    tracker = AdsbTracker(_params(silence_s=5.0))
    frames = _frames(0x4840D6, duration=6.0)
    for f in frames:
        tracker.process(f)
    tracker.advance(frames[-1].stamp + 4.0)
    assert "4840d6" in tracker.tracks
    tracker.advance(frames[-1].stamp + 6.0)
    assert not tracker.tracks and [t.icao24 for t in tracker.ended] == ["4840d6"]
    later = [Frame(f.stamp + 100.0, f.hex) for f in frames]
    for f in later:
        tracker.process(f)
    assert "4840d6" in tracker.tracks and tracker.stats["tracks_started"] == 2


def test_without_a_receiver_the_first_position_is_the_datum():
    tracker = AdsbTracker(AdsbParams(particles=20))
    out = []
    for f in _frames(0x4840D6, duration=6.0):
        out += tracker.process(f)
    assert tracker.datum is not None
    first = geodetic_to_ned(tracker.datum[0], tracker.datum[1], tracker.datum[2], RECEIVER)
    assert np.linalg.norm(np.asarray(first)[:2]) < 200.0  # the second frame resolved the first pair
    assert tracker.datum[2] == pytest.approx(3100.0, abs=10.0)  # its baro altitude [m]
    assert out and all(abs(e.estimate.x[2]) < 50.0 for e in out)


def _aged_flight(seed: int, duration_s: float):
    """A straight flight (158 m/s) whose positions are broadcast 0-0.2 s after they were valid
    (uniform, new at every frame: a transponder's GNSS at 5 Hz, as the shared flight shows),
    2 positions/s and 2 velocities/s: ``(frames, [(stamp, n, e) of each position's truth])``."""
    rng = np.random.default_rng(seed)
    icao, v = 0x4840D6, np.array([150.0, 50.0, 0.0])
    frames, truth = [], []
    for k in range(int(duration_s * 2)):
        sent = T0 + 0.5 * k + rng.uniform(-0.05, 0.05)
        n, e, d = (np.array([0.0, 0.0, -3000.0]) + v * (sent - T0 - rng.uniform(0.0, 0.2)))
        lat, lon, h = ned_to_geodetic(n, e, d, RECEIVER)
        frames.append(Frame(sent, position(icao, float(lat), float(lon), float(h) / FT, bool(k % 2))))
        frames.append(Frame(sent + 0.125, velocity(icao, v[0] / KT, v[1] / KT, 0.0)))
        truth.append((sent, n, e))
    return frames, truth


def test_positions_with_a_white_age_are_averaged_not_followed():
    """Positions stamped at reception carry the transponder's latency, new at every frame: the
    receiver's age floor (``position_timing``) lets the filter average it, and its prediction of
    held-out positions beats the straight line between their neighbours (RMS). The model's own
    floor, meant for a network's state vectors, lets the track follow every position: it does not."""
    frames, truth = _aged_flight(1, 600.0)
    held = set(range(4, len(truth), 5))
    sent = [f for k, f in enumerate(frames) if k // 2 not in held or k % 2]
    kept = np.array([p for k, p in enumerate(truth) if k not in held])  # the line: their exact values

    def rms_errors(params):
        _, out = _run(sent, params)
        est = sorted((te.estimate for te in out), key=lambda e: e.t)
        t, x = np.array([e.t for e in est]), np.array([e.x[:2] for e in est])
        f_err, l_err = [], []
        for k in sorted(held):
            s, n, e = truth[k]
            measured = np.array([n, e])  # the position the frame carries (before CPR's 1.5 m)
            if s < T0 + 20.0:
                continue  # the filter's start
            est_ne = [np.interp(s, t, x[:, i]) for i in range(2)]
            line = [np.interp(s, kept[:, 0], kept[:, 1 + i]) for i in range(2)]
            f_err.append(np.hypot(*(np.array(est_ne) - measured)))
            l_err.append(np.hypot(*(np.array(line) - measured)))
        return np.sqrt(np.mean(np.square(f_err))), np.sqrt(np.mean(np.square(l_err)))

    f_floor, line = rms_errors(_params())
    f_model, _ = rms_errors(_params(position_timing=0.07))
    # RMS, not the median: the age is uniform, the line's error (three of them) more Gaussian,
    # so the median favours the line; measured RMS 10.9 / 13.1 / 12.8 m (seed 1)
    assert f_floor < 0.94 * line and f_floor < 0.94 * f_model
