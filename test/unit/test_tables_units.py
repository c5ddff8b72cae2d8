"""Table rows -> samples: every unit conversion against a figure computed by hand."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from shepf_ros.estimation.samples import AltitudeSample, FixSample, VelocitySample
from shepf_ros.io.tables.columns import TableError, nacp_sigma_m, normalise, parse_column_map
from shepf_ros.io.tables.samples import flight_samples


def row(**overrides):
    base = {"timestamp": "2019-05-24 21:18:39", "icao24": "4B43AC", "latitude": 47.3665,
            "longitude": 8.5007, "altitude": 10_000.0, "geoaltitude": 10_500.0, "groundspeed": 100.0,
            "track": 90.0, "vertical_rate": 1_000.0}
    return {**base, **overrides}


def samples_of(*rows):
    samples, counts = flight_samples(normalise(pd.DataFrame(list(rows))))
    by_kind = {kind: [s for s in samples if isinstance(s, kind)] for kind in (FixSample, AltitudeSample,
                                                                              VelocitySample)}
    return by_kind, counts


def test_feet_knots_and_feet_per_minute_become_metres_and_metres_per_second():
    s, _ = samples_of(row())
    fix, alt, vel = s[FixSample][0], s[AltitudeSample][0], s[VelocitySample][0]
    assert fix.stamp == 1558732719.0  # 2019-05-24 21:18:39 UTC, by hand (date -u -d ... +%s)
    assert fix.alt_m == pytest.approx(3200.4, abs=1e-9)  # 10 500 ft x 0.3048
    assert alt.alt_m == pytest.approx(3048.0, abs=1e-9)  # the barometric 10 000 ft
    # 100 kt due east (1 NM = 1852 m per hour), 1000 ft/min up = 5.08 m/s, i.e. d negative
    np.testing.assert_allclose(vel.v_ned, [0.0, 51.44444444, -5.08], atol=1e-8)
    s, _ = samples_of(row(track=225.0, vertical_rate=-600.0))
    np.testing.assert_allclose(s[VelocitySample][0].v_ned, [-36.37671, -36.37671, 3.048], atol=1e-5)


def test_nacp_sets_the_horizontal_sigma_from_its_95_percent_bound():
    # the 2-D 95 % radius is sigma sqrt(-2 ln 0.05) = 2.4477 sigma
    assert nacp_sigma_m(9) == pytest.approx(30.0 / 2.4477, rel=1e-4)
    assert nacp_sigma_m(8) == pytest.approx(92.6 / 2.4477, rel=1e-4)  # 0.05 NM
    assert nacp_sigma_m(11) == pytest.approx(1.2256, rel=1e-4)
    assert math.isnan(nacp_sigma_m(0)) and math.isnan(nacp_sigma_m(float("nan")))
    s, _ = samples_of(row(NACp=10), row(timestamp="2019-05-24 21:18:40", NACp=0))
    with_nacp, without = s[FixSample]
    sigma = 10 / 2.4477  # NACp 10: 10 m
    np.testing.assert_allclose(np.diag(with_nacp.covariance_enu), [sigma**2, sigma**2, 625.0], rtol=1e-4)
    np.testing.assert_allclose(np.diag(without.covariance_enu), [225.0, 225.0, 625.0])  # 15 m, 25 m


def test_last_position_stamps_the_fix_and_a_repeated_one_is_no_new_fix():
    s, counts = samples_of(row(last_position=1558732718737),  # ms: 0.263 s before the row
                           row(timestamp="2019-05-24 21:18:40", last_position=1558732718737),
                           row(timestamp="2019-05-24 21:18:41", last_position=1558732720.5))  # s
    assert [f.stamp for f in s[FixSample]] == pytest.approx([1558732718.737, 1558732720.5])
    assert counts["stale_position"] == 1
    assert [a.stamp for a in s[AltitudeSample]] == [1558732719.0, 1558732720.0, 1558732721.0]


def test_epoch_seconds_and_datetimes_give_the_same_stamps_and_nan_gives_no_sample():
    as_text = normalise(pd.DataFrame([row()]))
    as_epoch = normalise(pd.DataFrame([row(timestamp=1558732719)]))
    as_datetime = normalise(pd.DataFrame([row(timestamp=pd.Timestamp("2019-05-24 23:18:39+02:00"))]))
    assert as_text["t_s"][0] == as_epoch["t_s"][0] == as_datetime["t_s"][0] == 1558732719.0
    s, counts = samples_of(row(geoaltitude=math.nan, altitude=math.nan, groundspeed=math.nan))
    assert math.isnan(s[FixSample][0].alt_m) and not s[AltitudeSample] and not s[VelocitySample]
    assert counts["altitude_missing"] == 1 and counts["velocity_missing"] == 1


def test_column_map_and_its_errors():
    assert parse_column_map("timestamp=time, icao24=hex") == {"time": "timestamp", "hex": "icao24"}
    with pytest.raises(TableError, match="not new=old"):
        parse_column_map("timestamp")
    with pytest.raises(TableError, match="'latitude' is not numeric"):
        normalise(pd.DataFrame([row(latitude="north")]))
    with pytest.raises(TableError, match="no usable aircraft address in row 1"):
        normalise(pd.DataFrame([row(), row(icao24="../etc")]))  # it names an output folder
    with pytest.raises(TableError, match="neither datetimes nor epoch seconds"):
        normalise(pd.DataFrame([row(timestamp="yesterday")]))


def test_an_opensky_state_vector_table_is_read_in_its_own_si_units():
    """OpenSky's state-vector datasets (time, lat, lon, metres, m/s, lastposupdate): recognised
    by their columns, and the same samples as the traffic-convention row of the same state; the
    figures by hand (3048 m, 51.44 m/s east, 5.08 m/s up)."""
    states = {"time": 1558732719, "icao24": "4b43ac", "lat": 47.3665, "lon": 8.5007,
              "baroaltitude": 3048.0, "geoaltitude": 3200.4, "velocity": 51.444444444444,
              "heading": 90.0, "vertrate": 5.08, "lastposupdate": 1558732718.5, "callsign": "REGA1 ",
              "onground": False, "alert": False, "spi": False, "squawk": "7100", "lastcontact": 1558732719.0,
              "hour": 1558731600}
    s, _ = samples_of(states)
    fix, alt, vel = s[FixSample][0], s[AltitudeSample][0], s[VelocitySample][0]
    assert fix.stamp == 1558732718.5 and alt.stamp == 1558732719.0  # the fix when the position came
    assert (fix.lat_deg, fix.lon_deg) == (47.3665, 8.5007)
    assert fix.alt_m == pytest.approx(3200.4, abs=1e-6) and alt.alt_m == pytest.approx(3048.0, abs=1e-6)
    np.testing.assert_allclose(vel.v_ned, [0.0, 51.444444444444, -5.08], atol=1e-6)
    theirs, _ = samples_of(row(last_position=1558732718.5, callsign="REGA1"))
    for kind in (FixSample, AltitudeSample, VelocitySample):
        a, b = s[kind][0], theirs[kind][0]
        assert a.stamp == b.stamp
        for name in ("lat_deg", "lon_deg", "alt_m", "v_ned"):
            if hasattr(a, name):
                np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9)
    # a traffic-convention table with a 'time' column as well is not taken for one
    mixed = normalise(pd.DataFrame([{**row(), "time": 1.0}]))
    assert mixed["altitude"].iloc[0] == 10_000.0 and mixed["t_s"].iloc[0] == 1558732719.0
