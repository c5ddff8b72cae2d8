"""One estimator per aircraft: interleaved aircraft give the tracks each gives alone, in one
shared NED frame at the receiver; silent aircraft are dropped; a first position decides the
datum when no receiver is configured."""
import sys
from pathlib import Path

import numpy as np
import pytest

from shepf_ros.core.geodesy import Datum, geodetic_to_ned
from shepf_ros.io.adsb.frames import Frame
from shepf_ros.io.adsb.params import AdsbParams
from shepf_ros.io.adsb.tracker import AdsbTracker

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsb_synthetic import straight_flight  # noqa: E402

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
