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
    ScenarioFrame,
    UavPreset,
    odometry_velocity,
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
        UavPreset("x", "/c", TWIST, pose_topic="/p")
    with pytest.raises(ValueError, match="origin"):
        ScenarioFrame((0.0, 1.0))
    assert setpoint_ticks(50.0, 0.001) == 20 and setpoint_ticks(None, 0.001) is None
    for rate in (30.0, 0.0, -5.0, 2000.0, math.inf):
        with pytest.raises(ValueError, match="setpoint_rate_hz"):
            setpoint_ticks(rate, 0.001)
