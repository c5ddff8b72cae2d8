"""Positions resolved frame by frame (rs1090 local / pair decoding) against the fields rs1090
itself decoded in the shared recording (the oracle); NACp -> covariance (the type code gives
none); implausible jumps rejected and counted; the receiver's samples and their units."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from adsb_data import CDG, rows

from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    AltitudeSample,
    FixSample,
    VelocitySample,
)
from shepf_ros.io.adsb.accuracy import fix_covariance, horizontal_sigma
from shepf_ros.io.adsb.decode import decode
from shepf_ros.io.adsb.frames import Frame
from shepf_ros.io.adsb.positions import PositionResolver, PositionRules
from shepf_ros.io.adsb.receiver import AdsbReceiver

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsb_synthetic import position  # noqa: E402


def test_cpr_pairing_matches_rs1090_on_the_shared_flight():
    resolver = PositionResolver(PositionRules())
    checked = 0
    for row in rows():
        if row.get("bds") not in ("05", "06"):
            continue
        got = resolver.resolve(row["timestamp"], row["frame"], decode(row["frame"]), CDG[:2])
        assert not isinstance(got, str), (row, got)
        assert got == pytest.approx((row["latitude"], row["longitude"]), abs=1e-9), row
        checked += 1
    assert checked == 3919  # every position of the flight: 1349 on the surface, 2570 airborne


def test_without_a_receiver_airborne_pairs_resolve_and_surface_frames_wait():
    resolver = PositionResolver(PositionRules())
    out = [resolver.resolve(r["timestamp"], r["frame"], decode(r["frame"]), None)
           for r in rows() if r.get("bds") in ("05", "06")]
    resolved = [o for o in out if not isinstance(o, str)]
    assert {o for o in out if isinstance(o, str)} == {"unresolved"}
    assert len(resolved) > 2500  # the airborne ones, once the first pair came


def test_nacp_bounds_to_sigma_and_the_type_code_gives_none():
    assert horizontal_sigma(9) == pytest.approx(30.0 / 2.4477, rel=1e-4)  # EPU < 30 m
    assert horizontal_sigma(11) == pytest.approx(3.0 / 2.4477, rel=1e-4)  # EPU < 3 m
    assert horizontal_sigma(0) is None and horizontal_sigma(None) is None
    cov, kind = fix_covariance(10.0)
    assert kind == COVARIANCE_TYPE_DIAGONAL_KNOWN and np.allclose(np.diag(cov), [100.0, 100.0, 400.0])


def test_an_implausible_jump_is_rejected_and_counted():
    icao = 0x4840D6
    rx = AdsbReceiver(PositionRules(), reference=(48.7, 2.3))
    frames = [Frame(100.0, position(icao, 48.70, 2.30, 10000, False)),
              Frame(100.5, position(icao, 48.70, 2.301, 10000, True)),
              Frame(101.0, position(icao, 49.20, 2.30, 10000, False)),  # 55 km in 0.5 s
              Frame(101.5, position(icao, 48.70, 2.302, 10000, True))]
    out = [rx.receive(f) for f in frames]
    assert [o.position is not None for o in out] == [False, True, False, True]
    assert rx.stats["positions_rejected"] == 1 and rx.stats["positions"] == 2


def test_receiver_samples_units_and_frames():
    rx = AdsbReceiver(PositionRules(), reference=CDG[:2])
    samples = []
    for row in rows()[:3000]:
        got = rx.receive(Frame(row["timestamp"], row["frame"]))
        if got is not None:
            samples += got.samples
    fixes = [s for s in samples if isinstance(s, FixSample)]
    assert fixes and all(math.isnan(f.alt_m) for f in fixes)
    # no operational status in this recording: its type code 11 (rs1090's NUCp 7) is a containment
    # bound of unknown kind, so the fixes leave the noise to the model's adapted R0
    assert all(f.covariance_type == COVARIANCE_TYPE_UNKNOWN and f.covariance_enu is None for f in fixes)
    alts = [s for s in samples if isinstance(s, AltitudeSample)]
    assert all(abs(a.alt_m - 575 * 0.3048) < 200 for a in alts[:10])  # at the gate: 575 ft [m]
    # a velocity row of the recording: 160.9 kt on 263.9 deg climbing 2176 ft/min -> NED [m/s]
    row = {"frame": "8d3933229914a182408c8a8bf9bb"}
    rx2 = AdsbReceiver(PositionRules())
    rx2.receive(Frame(0.0, position(0x393322, 49.0, 2.5, 1000, False)))  # makes the address known
    v = rx2.receive(Frame(1.0, row["frame"])).samples[0]
    assert isinstance(v, VelocitySample)
    speed, track = 160.90059 * 1852 / 3600, math.radians(263.93508)
    expected = [speed * math.cos(track), speed * math.sin(track), -2176 * 0.3048 / 60]
    assert v.v_ned == pytest.approx(expected, rel=1e-6)
    assert rx.stats["duplicates"] > 0 and rx.stats["decode_failures"] == 0
    assert rx.receive(Frame(2.0, "8d3933229914a182408c8a8bf9bc")) is None  # bad parity
    assert rx.receive(Frame(2.0, "zz")) is None and rx.stats["decode_failures"] == 2


def test_a_moving_surface_position_gives_no_velocity_and_a_stopped_one_zero():
    """The surface movement field is coarser than the positions (on the shared flight it differs
    from their motion by 0.78 m/s median, 1.8 m/s at 2.5-5 m/s) and slow its angle can be the
    heading (pushed back, the aircraft moves tail first): a moving surface position gives no
    velocity, counted; a stopped one (groundspeed 0) gives zero, whatever its angle."""
    rx = AdsbReceiver(PositionRules(), reference=CDG[:2])
    moving = stopped = 0
    for row in rows():
        got = rx.receive(Frame(row["timestamp"], row["frame"]))
        if row.get("bds") != "06" or got is None or got.position is None:
            continue
        velocities = [s for s in got.samples if isinstance(s, VelocitySample)]
        if decode(row["frame"])["groundspeed"] > 0:
            assert velocities == [], row
            moving += 1
        else:
            assert len(velocities) == 1 and not np.any(velocities[0].v_ned), row
            stopped += 1
    assert moving > 1000 and stopped > 100  # the pushback, the taxi and the roll; the gate, the holds
    assert rx.stats["surface_movement_unused"] == moving
