"""io.convert, io.messages, io.atmosphere: message <-> sample conversions against closed forms
and the ISA table."""
import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from shepf_ros.core.frames import GRAVITY
from shepf_ros.estimation.samples import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    AltitudeSample,
    FixSample,
    ImuSample,
    VelocitySample,
)
from shepf_ros.io import atmosphere, convert, messages

G = GRAVITY
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _ros_types():
    pytest.importorskip("sensor_msgs.msg")
    return messages.MessageTypes.ros()


@pytest.fixture(params=["ros", "rosbags"])
def types(request):
    return _ros_types() if request.param == "ros" else messages.MessageTypes.rosbags(TYPESTORE)


def test_stamps():
    class Stamp:
        sec, nanosec = 1700000000, 250000000

    assert convert.stamp_to_sec(Stamp) == 1700000000.25
    assert messages.sec_to_sec_nanosec(12.5) == (12, 500000000)
    assert messages.sec_to_sec_nanosec(0.9999999999) == (1, 0)  # carry, nanosec < 1e9
    with pytest.raises(ValueError):
        messages.sec_to_sec_nanosec(math.nan)


def test_isa_against_the_standard_atmosphere_table():
    # ICAO standard atmosphere (Doc 7488): pressure [Pa] at geopotential altitude [m].
    for h, p in ((0.0, 101325.0), (1000.0, 89874.6), (5000.0, 54019.9), (10000.0, 26436.3)):
        assert atmosphere.isa_altitude(p) == pytest.approx(h, abs=0.5)
        assert atmosphere.isa_pressure(h) == pytest.approx(p, abs=1.0)  # the table's 0.01 hPa
    # a QNH above standard shifts the same pressure to a higher altitude (about 8.3 m / hPa near MSL)
    assert atmosphere.isa_altitude(101325.0, qnh_pa=101425.0) == pytest.approx(8.3, abs=0.2)


def test_pressure_variance_propagated_by_the_slope(types):
    class Msg:
        header = types.Header(stamp=types.Time(sec=3, nanosec=0), frame_id="baro")
        fluid_pressure = 54019.9
        variance = 4.0  # Pa^2

    s = convert.fluid_pressure_to_sample(Msg, 101325.0)
    dp = 0.01
    p0 = Msg.fluid_pressure
    slope = (atmosphere.isa_altitude(p0 + dp) - atmosphere.isa_altitude(p0 - dp)) / (2 * dp)  # [m/Pa]
    assert s.stamp == 3.0 and s.alt_m == pytest.approx(5000.0, abs=0.5)
    assert s.var_m2 == pytest.approx(4.0 * slope**2, rel=1e-6)
    Msg.variance = 0.0
    assert convert.fluid_pressure_to_sample(Msg, 101325.0).var_m2 is None
    Msg.fluid_pressure = -1.0
    with pytest.raises(convert.ConversionError) as err:
        convert.fluid_pressure_to_sample(Msg, 101325.0)
    assert err.value.reason == "pressure_invalid"


def _imu(types, q, f, orientation_known=True):
    ocov = np.zeros(9)
    if not orientation_known:
        ocov[0] = -1.0
    return types.Imu(header=types.Header(stamp=types.Time(sec=1, nanosec=0), frame_id="imu"),
                     orientation=types.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                     orientation_covariance=ocov,
                     angular_velocity=types.Vector3(x=0.0, y=0.0, z=0.0),
                     angular_velocity_covariance=np.zeros(9),
                     linear_acceleration=types.Vector3(x=f[0], y=f[1], z=f[2]),
                     linear_acceleration_covariance=np.zeros(9))


def test_imu_at_rest_reads_zero_kinematic_acceleration(types):
    a = convert.imu_to_sample(_imu(types, (0, 0, 0, 1), (0, 0, G)), "enu").a_ned  # FLU reads +g up
    np.testing.assert_allclose(a, 0.0, atol=1e-12)
    a = convert.imu_to_sample(_imu(types, (0, 0, 0, 1), (0, 0, -G)), "ned").a_ned  # FRD reads -g
    np.testing.assert_allclose(a, 0.0, atol=1e-12)


def test_imu_forward_acceleration_nose_north(types):
    # ENU: nose north = yaw +90 deg about up; 2 m/s^2 forward
    q = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    a = convert.imu_to_sample(_imu(types, q, (2.0, 0.0, G)), "enu").a_ned
    np.testing.assert_allclose(a, [2.0, 0.0, 0.0], atol=1e-12)
    a = convert.imu_to_sample(_imu(types, (0, 0, 0, 1), (2.0, 0.0, -G)), "ned").a_ned  # NED yaw 0 = north
    np.testing.assert_allclose(a, [2.0, 0.0, 0.0], atol=1e-12)


def test_imu_coordinated_turn_gives_the_centripetal_acceleration(types):
    # NED, heading north, bank phi right: specific force only along body z, -g / cos(phi)
    phi = math.radians(25.0)
    q = (math.sin(phi / 2), 0.0, 0.0, math.cos(phi / 2))
    a = convert.imu_to_sample(_imu(types, q, (0.0, 0.0, -G / math.cos(phi))), "ned").a_ned
    np.testing.assert_allclose(a, [0.0, G * math.tan(phi), 0.0], atol=1e-12)


def test_imu_without_orientation_or_with_zero_quaternion(types):
    with pytest.raises(convert.ConversionError) as err:
        convert.imu_to_sample(_imu(types, (0, 0, 0, 1), (0, 0, G), orientation_known=False))
    assert err.value.reason == "imu_no_orientation"
    with pytest.raises(convert.ConversionError) as err:
        convert.imu_to_sample(_imu(types, (0, 0, 0, 0), (0, 0, G)))
    assert err.value.reason == "imu_bad_orientation"


@pytest.mark.parametrize("frame", ["enu", "ned"])
def test_imu_builder_round_trip(types, frame):
    rng = np.random.default_rng(7)
    for _ in range(20):
        rpy = rng.uniform([-0.6, -0.3, -math.pi], [0.6, 0.3, math.pi])
        a = rng.normal(0.0, 2.0, 3)
        msg = messages.imu_to_msg(ImuSample(5.25, a), rpy, types, frame=frame)
        out = convert.imu_to_sample(msg, frame)
        assert out.stamp == 5.25
        np.testing.assert_allclose(out.a_ned, a, atol=1e-9)
        assert msg.angular_velocity_covariance[0] == -1.0


def test_twist_frames(types):
    msg = messages.velocity_to_msg(VelocitySample(2.0, np.array([1.0, 2.0, 3.0])), types, frame="enu")
    assert (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z) == (2.0, 1.0, -3.0)  # E, N, U
    np.testing.assert_array_equal(convert.twist_to_sample(msg, "enu").v_ned, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(convert.twist_to_sample(msg, "ned").v_ned, [2.0, 1.0, -3.0])
    with pytest.raises(ValueError):
        convert.twist_to_sample(msg, "nwu")


def test_navsatfix_round_trip_and_covariance_type(types):
    cov = np.diag([4.0, 9.0, 16.0])
    s = FixSample(12.5, 29.3, 90.9, 7000.0, covariance_enu=cov,
                  covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN)
    msg = messages.fix_to_msg(s, types)
    assert msg.position_covariance_type == COVARIANCE_TYPE_DIAGONAL_KNOWN and msg.status.status == 0
    back = convert.navsatfix_to_sample(msg)
    assert (back.stamp, back.lat_deg, back.lon_deg, back.alt_m) == (12.5, 29.3, 90.9, 7000.0)
    np.testing.assert_array_equal(back.covariance_enu, cov)
    no_fix = FixSample(1.0, 1.0, 2.0, 3.0, status=-1)
    unknown = convert.navsatfix_to_sample(messages.fix_to_msg(no_fix, types))
    assert unknown.covariance_enu is None and unknown.covariance_type == COVARIANCE_TYPE_UNKNOWN
    assert unknown.status == -1


def test_altitude_messages(types):
    msg = messages.altitude_to_msg(AltitudeSample(4.0, 5123.0), types)
    assert convert.point_altitude_to_sample(msg) == AltitudeSample(4.0, 5123.0, None)
    p = messages.altitude_to_pressure_msg(AltitudeSample(4.0, 5123.0), types, qnh_pa=100500.0)
    assert convert.fluid_pressure_to_sample(p, 100500.0).alt_m == pytest.approx(5123.0, abs=1e-6)


def test_rosbags_messages_serialise():
    t = messages.MessageTypes.rosbags(TYPESTORE)
    fix_msg = messages.fix_to_msg(FixSample(1.0, 1.0, 2.0, 3.0), t)
    imu_msg = messages.imu_to_msg(ImuSample(1.0, np.zeros(3)), (0, 0, 0), t)
    for msg, name in ((fix_msg, "sensor_msgs/msg/NavSatFix"), (imu_msg, "sensor_msgs/msg/Imu")):
        raw = TYPESTORE.serialize_cdr(msg, name)
        assert TYPESTORE.deserialize_cdr(raw, name).header.stamp.sec == 1


def test_pose_and_twist_layouts():
    P = np.arange(16.0).reshape(4, 4)
    P = P + P.T  # symmetric, distinct entries
    cov = messages.pose_covariance(P).reshape(6, 6)
    idx = [0, 1, 2, 5]  # x, y, z = n, e, d; rotation about z = psi
    np.testing.assert_array_equal(cov[np.ix_(idx, idx)], P)
    assert cov[3, 3] == cov[4, 4] == messages.UNKNOWN_ANGLE_VARIANCE
    assert np.count_nonzero(cov[3:5, :]) == 2
    track = messages.track_frame_velocity
    # flying east, a northward velocity is to the left
    np.testing.assert_allclose(track([100.0, 0.0, 5.0], math.pi / 2), [0.0, -100.0, 5.0], atol=1e-12)
    np.testing.assert_allclose(track([60.0, 80.0, 0.0], math.atan2(80, 60)), [100.0, 0, 0], atol=1e-12)
    tw = messages.twist_covariance(0.5).reshape(6, 6)
    assert tw[0, 0] == tw[2, 2] == 0.25 and tw[5, 5] == messages.UNKNOWN_ANGLE_VARIANCE
