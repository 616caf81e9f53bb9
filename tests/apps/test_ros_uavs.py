"""UAV presets: frames and rotations against SciPy's, the presets' own checks (no ROS)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from safeteleop.apps.ros.output_stage import setpoint_ticks
from safeteleop.apps.ros.uavs import (
    TWIST,
    UAVS,
    PoseRate,
    ScenarioFrame,
    UavPreset,
    odometry_velocity,
    px4_attitude,
    px4_state,
    rotate,
    yaw_of,
    yaw_quaternion,
)

finite = st.floats(-1e3, 1e3, allow_nan=False)
vectors = st.tuples(finite, finite, finite).map(np.array)
quaternions = st.tuples(*[st.floats(-1, 1) for _ in range(4)]).filter(
    lambda q: sum(x * x for x in q) > 1e-3
)
angles = st.floats(-10.0, 10.0)


def hamilton(a, b):
    """The quaternion product a·b, (x, y, z, w) order, written out."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


@given(quaternions, vectors)
def test_rotation_is_q_v_q_conjugate(q, v):
    """Body → world as the quaternion sandwich q·(v, 0)·q*, independently of SciPy."""
    unit = np.array(q) / np.linalg.norm(q)
    conjugate = unit * [-1, -1, -1, 1]
    expected = hamilton(hamilton(unit, [*v, 0.0]), conjugate)[:3]
    np.testing.assert_allclose(rotate(q, v), expected, atol=1e-9 * (1 + np.abs(v).max()))


@pytest.mark.filterwarnings("ignore:Gimbal lock")
@given(quaternions)
def test_heading_is_the_yaw_of_scipys_zyx_angles(q):
    yaw, pitch, _ = Rotation.from_quat(q).as_euler("ZYX")
    if abs(abs(pitch) - math.pi / 2) < 1e-3:  # pointing straight up: no heading
        return
    assert math.isclose(math.remainder(yaw_of(q) - yaw, 2 * math.pi), 0.0, abs_tol=1e-7)


@given(angles)
def test_a_level_heading_round_trips(yaw):
    assert math.isclose(
        math.remainder(yaw_of(yaw_quaternion(yaw)) - yaw, 2 * math.pi), 0.0, abs_tol=1e-9
    )


def test_a_zero_or_non_finite_orientation_is_refused_by_name():
    for q in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)):
        with pytest.raises(ValueError, match="orientation"):
            rotate(q, np.ones(3))


@given(vectors, vectors, angles, st.sampled_from([2, 3]))
def test_the_scenario_frame_is_a_rotation_about_up_and_a_shift(origin, p, yaw, m):
    frame = ScenarioFrame(tuple(origin), yaw)
    turn = Rotation.from_euler("z", yaw)
    scenario_p = p[:m]
    world = frame.to_world(scenario_p)
    padded = np.zeros(3)
    padded[:m] = scenario_p
    np.testing.assert_allclose(world, origin + turn.apply(padded), atol=1e-9)
    back_p, back_v = frame.to_scenario(world, turn.apply(padded), m)
    np.testing.assert_allclose(back_p, scenario_p, atol=1e-9)
    np.testing.assert_allclose(back_v, scenario_p, atol=1e-9)


@given(vectors, angles, angles, st.sampled_from([2, 3]))
def test_setpoints_in_the_world_and_in_the_yaw_frame(v, yaw, heading, m):
    frame = ScenarioFrame((1.0, -2.0, 0.5), yaw)
    padded = np.zeros(3)
    padded[:m] = v[:m]
    world = Rotation.from_euler("z", yaw).apply(padded)
    np.testing.assert_allclose(frame.command(v[:m]), world, atol=1e-9)
    body = Rotation.from_euler("z", heading).inv().apply(world)  # hector's cmd_vel
    np.testing.assert_allclose(frame.command(v[:m], heading, "yaw"), body, atol=1e-9)
    for kind, setpoint in (("world", world), ("yaw", body)):
        np.testing.assert_allclose(frame.from_command(setpoint, m, heading, kind), v[:m], atol=1e-9)


def odometry(frame_id, child, q, v):
    orientation = SimpleNamespace(x=q[0], y=q[1], z=q[2], w=q[3])
    return SimpleNamespace(
        header=SimpleNamespace(frame_id=frame_id),
        child_frame_id=child,
        pose=SimpleNamespace(pose=SimpleNamespace(orientation=orientation)),
        twist=SimpleNamespace(
            twist=SimpleNamespace(linear=SimpleNamespace(x=v[0], y=v[1], z=v[2]))
        ),
    )


@given(quaternions, vectors)
def test_odometry_twist_is_read_in_its_child_frame(q, v):
    world = Rotation.from_quat(q).apply(v)
    scale = 1e-9 * (1 + np.abs(v).max())
    np.testing.assert_allclose(
        odometry_velocity(odometry("map", "base_link", q, v)), world, atol=scale
    )
    for child in ("", "map", "/map"):  # no body frame named: the twist is the world's
        np.testing.assert_allclose(odometry_velocity(odometry("map", child, q, v)), v)


def test_the_mavros_preset_speaks_mavros():
    mavros = UAVS["mavros"]
    assert (mavros.command_topic, mavros.command_type) == (
        "/mavros/setpoint_velocity/cmd_vel",
        "geometry_msgs/TwistStamped",
    )
    assert (mavros.pose_topic, mavros.velocity_topic, mavros.odom_topic) == (
        "/mavros/local_position/pose",
        "/mavros/local_position/velocity_local",
        None,
    )
    assert mavros.refuse_stale and mavros.setpoint_rate_hz > 2.0  # PX4's OFFBOARD minimum
    assert UAVS["hector"].command_frame == "yaw"
    assert not UAVS["generic"].refuse_stale and UAVS["generic"].setpoint_rate_hz is None


def test_bad_presets_and_rates_are_refused_by_name():
    with pytest.raises(ValueError, match="command_type"):
        UavPreset("x", "/c", "geometry_msgs/Wrench", odom_topic="/o")
    with pytest.raises(ValueError, match="command_frame"):
        UavPreset("x", "/c", TWIST, command_frame="body", odom_topic="/o")
    with pytest.raises(ValueError, match="odom_topic"):
        UavPreset("x", "/c", TWIST)  # no state at all
    with pytest.raises(ValueError, match="odom_topic"):
        UavPreset("x", "/c", TWIST, odom_topic="/o", pose_topic="/p")  # two states
    with pytest.raises(ValueError, match="odom_type"):
        UavPreset("x", "/c", TWIST, odom_topic="/o", odom_type="px4_msgs/Odometry")
    with pytest.raises(ValueError, match="state_profile"):
        UavPreset("x", "/c", TWIST, odom_topic="/o", state_profile="reliable")
    for stale in (0.0, -1.0, math.nan, 6.0):
        with pytest.raises(ValueError, match="stale_state_s"):
            UavPreset("x", "/c", TWIST, odom_topic="/o", stale_state_s=stale)
    for name in ("", "2cf", "cf 1", "cf/1", "../x"):
        with pytest.raises(ValueError, match="uav_name must be a ROS name"):
            UAVS["crazyflie"].named(name)
    with pytest.raises(ValueError, match="origin"):
        ScenarioFrame((0.0, 1.0))
    assert setpoint_ticks(50.0, 0.001) == 20 and setpoint_ticks(None, 0.001) is None
    for rate in (30.0, 0.0, -5.0, 2000.0, math.inf):
        with pytest.raises(ValueError, match="setpoint_rate_hz"):
            setpoint_ticks(rate, 0.001)


def ned_to_enu(v):
    """NED → ENU written out: east is NED's y, north its x, up minus its z."""
    return np.array([v[1], v[0], -v[2]])


def frd_to_ned(q_wxyz, v):
    """A body FRD vector in NED: q v q* with q (w, x, y, z), by the Hamilton product."""
    w, x, y, z = q_wxyz
    q = np.array([x, y, z, w]) / np.linalg.norm([x, y, z, w])
    conjugate = q * np.array([-1, -1, -1, 1])
    return hamilton(hamilton(q, np.array([*v, 0.0])), conjugate)[:3]


@given(quaternions, vectors, vectors, st.sampled_from([1, 2, 3]), st.sampled_from([1, 2]))
def test_px4_odometry_reads_as_enu_in_every_frame(q, p, v, velocity_frame, pose_frame):
    q_wxyz = (q[3], q[0], q[1], q[2])
    message = SimpleNamespace(
        pose_frame=pose_frame, position=p, q=q_wxyz, velocity_frame=velocity_frame, velocity=v
    )
    position, velocity, heading = px4_state(message)
    np.testing.assert_allclose(position, ned_to_enu(p), atol=1e-9)
    expected = ned_to_enu(frd_to_ned(q_wxyz, v) if velocity_frame == 3 else v)
    np.testing.assert_allclose(velocity, expected, atol=1e-9 * (1 + np.abs(v).max()))
    forward = ned_to_enu(frd_to_ned(q_wxyz, (1.0, 0.0, 0.0)))
    if np.hypot(forward[0], forward[1]) > 1e-6:
        assert math.isclose(
            math.cos(heading - math.atan2(forward[1], forward[0])), 1.0, abs_tol=1e-9
        )


def test_px4_odometry_of_an_unknown_frame_or_attitude_is_not_a_state():
    unknown = SimpleNamespace(
        pose_frame=0, position=(1, 2, 3), q=(1, 0, 0, 0), velocity_frame=4, velocity=(1, 0, 0)
    )
    position, velocity, _ = px4_state(unknown)
    assert np.isnan(position).all() and np.isnan(velocity).all()
    no_attitude = SimpleNamespace(
        pose_frame=1, position=(1, 2, 3), q=(math.nan,) * 4, velocity_frame=3, velocity=(1, 0, 0)
    )
    position, velocity, heading = px4_state(no_attitude)
    assert np.isfinite(position).all() and np.isnan(velocity).all() and heading == 0.0


@given(angles)
def test_px4_attitude_is_the_level_heading_read_back(heading):
    message = SimpleNamespace(
        pose_frame=1,
        position=(0, 0, 0),
        q=px4_attitude(heading),
        velocity_frame=3,
        velocity=(2.0, 0.0, 0.0),
    )
    _, velocity, read = px4_state(message)
    assert math.isclose(math.cos(read - heading), 1.0, abs_tol=1e-9)
    np.testing.assert_allclose(
        velocity, [2 * math.cos(heading), 2 * math.sin(heading), 0], atol=1e-9
    )


class Maker:
    """A transport's message factory for the presets (the ROS 2 types, no DDS)."""

    label = "ROS 2"

    def message(self, name):
        from safeteleop.apps.ros.ros2.bridge import ros2_name
        from safeteleop.apps.ros.ros2.messages import TYPES

        return TYPES[ros2_name(name)]()

    def stamp(self):
        from safeteleop.apps.ros.ros2.messages import Time

        return Time(sec=1_800_000_000, nanosec=5)


@given(vectors)
def test_px4_setpoints_are_ned_velocity_with_every_other_field_not_controlled(v):
    pytest.importorskip("cyclonedds")
    px4 = UAVS["px4"]
    message = px4.command_message(Maker(), v)
    np.testing.assert_allclose(message.velocity, ned_to_enu(v), rtol=1e-6, atol=1e-3)
    for field in ("position", "acceleration", "jerk"):
        assert all(math.isnan(x) for x in getattr(message, field))
    assert math.isnan(message.yaw) and message.yawspeed == 0.0
    assert message.timestamp > 1.6e15  # µs since 1970: after 2020
    np.testing.assert_allclose(px4.read_command(message), v, rtol=1e-6, atol=1e-3)
    beat = px4.heartbeat(Maker())
    assert beat.velocity and not any(
        getattr(beat, f)
        for f in ("position", "acceleration", "attitude", "body_rate", "thrust_and_torque")
    )
    assert not beat.direct_actuator and beat.timestamp > 1.6e15


@given(vectors)
def test_ardupilot_and_crazyflie_setpoints_say_their_frame(v):
    pytest.importorskip("cyclonedds")
    ardupilot = UAVS["ardupilot"].command_message(Maker(), v)
    assert ardupilot.header.frame_id == "map"  # AP_DDS ignores any other than map/base_link
    assert [ardupilot.twist.linear.x, ardupilot.twist.linear.y, ardupilot.twist.linear.z] == list(v)
    crazyflie = UAVS["crazyflie"].command_message(Maker(), v)
    assert [crazyflie.vel.x, crazyflie.vel.y, crazyflie.vel.z] == list(v)
    assert crazyflie.yaw_rate == 0.0 and crazyflie.header.stamp.sec == 1_800_000_000
    np.testing.assert_array_equal(UAVS["crazyflie"].read_command(crazyflie), v)


def test_the_crazyflie_topics_take_the_robot_name():
    cf = UAVS["crazyflie"]
    assert cf.named(None).command_topic == "/cf1/cmd_velocity_world"
    named = cf.named("cf7")
    assert (named.command_topic, named.pose_topic) == ("/cf7/cmd_velocity_world", "/cf7/pose")
    assert not any(UAVS[n].ros1 for n in ("px4", "ardupilot", "crazyflie"))
    assert all(UAVS[n].ros1 for n in ("generic", "mavros", "hector"))


@given(vectors, vectors, st.floats(0.005, 0.05))
def test_the_pose_rate_of_a_steady_flight_is_its_velocity(p0, v, period):
    rate = PoseRate()
    seen = [rate.update(i * period, p0 + v * i * period) for i in range(40)]
    assert seen[0] is None  # one pose: no rate yet
    np.testing.assert_allclose(seen[-1], v, rtol=1e-6, atol=1e-6 * (1 + np.abs(p0).max()))


def test_the_pose_rate_is_not_fooled_by_bunched_stamps_and_restarts_after_a_gap():
    rate = PoseRate()
    v = np.array([0.0, 1.0, 0.0])
    speeds = []
    for i in range(200):
        captured = 0.01 * i  # where the UAV was, every 10 ms
        # A publisher that stalls 40 ms and then sends its five poses at once, stamped
        # when sent: 0.1 ms apart, 10 ms of flight apart (a first difference: 100 m/s).
        stamp = captured if i % 20 > 4 else 0.01 * (i - i % 20 + 4) + 0.0001 * (i % 20)
        out = rate.update(stamp, v * captured)
        if out is not None:
            speeds.append(np.linalg.norm(out))
    # A transient of at most 2.5× the speed as the span averages the burst out.
    assert max(speeds) < 2.5 and np.median(speeds) == pytest.approx(1.0, abs=0.05)
    t = 0.01 * 199
    assert rate.update(t + 0.5, v * (t + 0.5)) is None  # after a gap: not differentiated across
    assert rate.update(t + 0.4, v * t) is None  # a stamp that runs backwards: the same


def test_the_pose_rate_takes_a_repeated_stamp_as_no_news():
    rate = PoseRate()
    for i in range(10):
        rate.update(0.01 * i, np.array([0.0, 0.01 * i, 0.0]))
    before = rate.velocity.copy()
    # A coarse clock stamps the next pose as the last: kept, not a restart.
    np.testing.assert_array_equal(rate.update(0.09, np.array([0.0, 0.5, 0.0])), before)
    np.testing.assert_allclose(rate.update(0.10, np.array([0.0, 0.10, 0.0])), [0, 1, 0])
    assert UAVS["crazyflie"].stale_state_s > 0.1 >= UAVS["px4"].stale_state_s
