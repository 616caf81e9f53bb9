"""The ROS 1 bridge against a real roscore: three nodes, the loop closes, watchdogs act."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from safeteleop.apps.ros.output_stage import AxisMap
from safeteleop.apps.ros.ros1 import bridge as ros_bridge
from safeteleop.apps.ros.watchdogs import NOT_ARMED
from safeteleop.config.scenario import load_scenario
from tests.cli import run_cli, start_cli
from tests.ros1_master import free_port, listening, master_env, own_master, start_roscore
from tests.ros_state import (
    SHARED_L2,
    assert_no_fast_command,
    replay_shared_autonomy,
    state_columns,
)
from tests.waiting import best_rate_hz, wait_for
from tests.waiting import stop_group as stop

try:
    ros_bridge.import_rospy()
    ROS_MISSING = shutil.which("roscore") is None and "roscore is not on PATH"
except ImportError:
    ROS_MISSING = "ROS 1 (python3-rospy) is not installed"

if ROS_MISSING and os.environ.get("CI"):
    pytest.fail(f"CI must run the ROS tests: {ROS_MISSING}", pytrace=False)
pytestmark = [pytest.mark.ros, pytest.mark.skipif(bool(ROS_MISSING), reason=str(ROS_MISSING))]

SCENARIO = load_scenario()
M = SCENARIO.dim


@pytest.fixture(scope="module")
def ros_env(tmp_path_factory):
    port = free_port()
    env = master_env(port, tmp_path_factory.mktemp("ros_home"), PYTHONUNBUFFERED="1")
    core = start_roscore(port, env)
    if not listening(port):
        pytest.fail("roscore did not start")
    os.environ.update({k: env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOSTNAME", "ROS_HOME")})
    rospy = ros_bridge.import_rospy()
    rospy.init_node("safeteleop_test_listener", anonymous=True, disable_signals=True)
    yield env
    os.killpg(core.pid, signal.SIGINT)
    core.wait(timeout=30)


def start(kind, env, *args):
    return start_cli("ros", kind, *args, env=env)


class Recorder:
    def __init__(self, force_type=None, force_topic="/phantom/force_feedback"):
        """Record the nodes' topics; the force as ``force_type`` (default WrenchStamped)."""
        rospy = ros_bridge.import_rospy()
        from geometry_msgs.msg import Twist, WrenchStamped
        from nav_msgs.msg import Odometry
        from std_msgs.msg import Float64MultiArray

        self.state, self.force, self.odom, self.cmd = [], [], [], []
        self.subscribers = [
            rospy.Subscriber(
                "/safeteleop/state",
                Float64MultiArray,
                lambda m: self.state.append((time.monotonic(), np.array(m.data))),
            ),
            rospy.Subscriber(
                force_topic,
                force_type or WrenchStamped,
                lambda m: self.force.append((time.monotonic(), m)),
            ),
            rospy.Subscriber(
                "/uav/odom", Odometry, lambda m: self.odom.append((time.monotonic(), m))
            ),
            rospy.Subscriber(
                "/uav/cmd_vel", Twist, lambda m: self.cmd.append((time.monotonic(), m))
            ),
        ]

    def close(self):
        for subscriber in self.subscribers:
            subscriber.unregister()


def columns(states):
    return state_columns(np.array([s for _, s in states]), M)


def test_the_loop_closes_over_ros_and_matches_the_in_process_generator(ros_env):
    recorder = Recorder()
    nodes = [
        start("uav", ros_env),
        start("operator", ros_env),
        start("generator", ros_env, "--method", "l2", "--k", "1", "--E-max", "0.05"),
    ]
    try:
        # The operator's plan reaches the wall region around 10–12 s of the scenario.
        def force_appeared():
            if len(recorder.state) < 5:
                return False
            data = columns(recorder.state)
            near = data["p"][:, 1] > 2.5  # within 1.5 m of the wall
            return near.any() and np.linalg.norm(data["F"][near], axis=1).max() > 0.1

        assert wait_for(force_appeared, 40), "no force appeared"
    finally:
        for node in nodes:
            stop(node)
        recorder.close()
    data = columns(recorder.state)
    assert np.max(data["p"][:, 1]) > 2.0  # flew towards the wall
    assert np.max(np.linalg.norm(data["F"], axis=1)) > 0.1  # the force appeared
    forces = [
        np.array([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]) for _, m in recorder.force
    ]
    assert max(np.linalg.norm(f) for f in forces) > 0.03  # newtons at the device
    # The same generator in this process, fed the inputs the node recorded.
    ok = data["fault"] == 0
    first = int(np.argmax(ok))
    generator = SCENARIO.condition("L2 k=1 E_max=0.05").law.create(
        SCENARIO.barriers, SCENARIO.dt, SCENARIO.K
    )
    for i in range(first, len(ok)):
        if not ok[i]:
            continue
        F = generator.step(data["p"][i], data["v"][i], data["x2d"][i])
        np.testing.assert_allclose(F, data["F"][i], atol=1e-9)


def test_with_shared_autonomy_the_generator_sends_the_filtered_command(ros_env):
    """``--authority shared``: the UAV node flies the CBF-filtered command the generator
    sends (equal to the in-process generator's on the recorded inputs), never the wall."""
    recorder = Recorder()
    nodes = [
        start("uav", ros_env),
        start("operator", ros_env),
        start("generator", ros_env, *SHARED_L2),
    ]
    try:

        def filtered():
            if len(recorder.state) < 5:
                return False
            data = columns(recorder.state)
            return np.count_nonzero(np.linalg.norm(data["F_ref"], axis=1) > 0.05) > 20

        assert wait_for(filtered, 40), "the filter never acted: " + (
            f"max |F_ref| {np.abs(columns(recorder.state)['F_ref']).max():.3g}, max y "
            f"{columns(recorder.state)['p'][:, 1].max():.3g}, faults "
            f"{set(columns(recorder.state)['fault'].tolist())}, {len(recorder.state)} states"
            if len(recorder.state) >= 5
            else f"{len(recorder.state)} states"
        )
    finally:
        for node in nodes:
            stop(node)
        recorder.close()
    data = columns(recorder.state)
    law = SCENARIO.condition("L2 k=1 E_max=0.05 sampled shared").law
    generator = law.create(SCENARIO.barriers, SCENARIO.dt, SCENARIO.K)
    sent = np.array([[m.linear.x, m.linear.y] for _, m in recorder.cmd])
    acted, matched = replay_shared_autonomy(generator, data, sent, rtol=1e-7)
    assert acted > 20 and matched >= 0.8 * acted
    assert np.all(data["p"][:, 1] < 4.0)  # the wall, never reached


def test_watchdogs_give_the_safe_state(ros_env):
    recorder = Recorder()
    uav = start("uav", ros_env)
    operator = start("operator", ros_env)
    generator = start("generator", ros_env)
    try:
        assert wait_for(
            lambda: len(recorder.state) > 20 and columns(recorder.state)["fault"][-1] == 0, 30
        )
        stop(uav)  # odometry stops
        killed = time.monotonic()
        assert wait_for(lambda: columns(recorder.state)["fault"][-1] == 1, 10)
        time.sleep(1.0)
        stale = [s for t, s in recorder.state if t > killed + 0.3]
        assert stale and all(np.all(s[1 + 4 * M : 1 + 5 * M] == 0) for s in stale)
        stop(operator)  # the device goes silent
        killed = time.monotonic()
        assert wait_for(lambda: int(columns(recorder.state)["fault"][-1]) & 2, 10)
        time.sleep(1.0)
        after = [m for t, m in recorder.cmd if t > killed + 0.8]
        assert after and all(m.linear.x == 0 and m.linear.y == 0 for m in after)
        quiet = [m for t, m in recorder.force if t > killed + 0.8]
        assert quiet and all(
            m.wrench.force.x == 0 and m.wrench.force.y == 0 and m.wrench.force.z == 0 for m in quiet
        )
        # Fresh data again: the state recovers by itself, the operator input needs a re-arm.
        uav = start("uav", ros_env)
        operator = start("operator", ros_env)
        assert wait_for(lambda: columns(recorder.state)["fault"][-1] == NOT_ARMED, 30), (
            "fresh input must wait for a re-arm"
        )
        # `rostopic pub -1` latches its message for 3 s: a connection that takes longer
        # on a loaded machine misses it, so a person (and this test) sends it again.
        for _ in range(3):
            arm = subprocess.run(
                ["rostopic", "pub", "-1", "/safeteleop/arm", "std_msgs/Empty"],
                env=ros_env,
                capture_output=True,
                timeout=30,
            )
            assert arm.returncode == 0, arm.stderr
            if wait_for(lambda: columns(recorder.state)["fault"][-1] == 0, 10):
                break
        faults = columns(recorder.state)["fault"]
        assert faults[-1] == 0, f"not re-armed: faults seen {sorted(set(faults[-200:]))}"
    finally:
        for node in (uav, operator, generator):
            stop(node)
        recorder.close()


def test_axis_map_round_trips():
    W = AxisMap().matrix(3)
    np.testing.assert_array_equal(W @ np.array([1.0, 2.0, 3.0]), [1.0, -3.0, 2.0])
    np.testing.assert_array_equal(W.T @ (W @ np.array([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="axis_map"):
        AxisMap(("+x", "+x"))


@pytest.mark.parametrize(
    "device, uav", [("generic", "generic"), ("omni", "mavros"), ("crtk", "generic")]
)
def test_the_launch_file_starts_the_three_nodes(ros_env, device, uav):
    # crtk: sawSensablePhantom's CRTK topics have a ROS 1 node too (/arm/measured_cp in,
    # /arm/servo_cf out), so the preset is offered by `ros` as well as `ros2`.
    from safeteleop.apps.ros.devices import DEVICES

    preset = DEVICES[device].named("arm") if DEVICES[device].namespace else DEVICES[device]
    recorder = Recorder(
        force_type=ros_bridge.ros1_class(preset.force_type), force_topic=preset.force_topic
    )
    launch = start_cli("ros", "launch", "--device", device, "--uav", uav, env=ros_env)
    try:
        assert wait_for(
            lambda: len(recorder.state) > 40 and np.max(columns(recorder.state)["p"][:, 1]) > 0.5,
            40,
        ), "the launched loop did not fly"
        assert wait_for(lambda: recorder.force, 5), "no force on the device's topic"
    finally:
        stop(launch)
        recorder.close()
    assert launch.returncode is not None
    assert recorder.force[-1][1]._type == preset.force_type


def test_a_hector_uav_reads_its_command_in_its_yaw_frame(ros_env):
    """hector_quadrotor's cmd_vel is in the frame turned by the heading: sent in the
    world frame instead, a 70° heading would fly the UAV off to the side."""
    recorder = Recorder()
    uav = start("uav", ros_env, "--uav", "hector", "_heading_deg:=70")
    operator = start("operator", ros_env)
    generator = start("generator", ros_env, "--uav", "hector", "--method", "l2")
    try:
        assert wait_for(
            lambda: len(recorder.state) > 5 and columns(recorder.state)["p"][:, 1].max() > 3.0, 45
        ), "the hector UAV never approached the wall"
    finally:
        for node in (uav, operator, generator):
            stop(node)
        recorder.close()
    data = columns(recorder.state)
    assert (4.0 - data["p"][:, 1]).min() > 0.0
    assert np.abs(data["p"][:, 0]).max() < 0.05  # straight at the wall, as planned


def test_a_pose_far_outside_the_workspace_commands_no_more_than_the_device_reaches(ros_env):
    rospy = ros_bridge.import_rospy()
    from geometry_msgs.msg import PoseStamped

    recorder = Recorder()
    uav = start("uav", ros_env)
    generator = start("generator", ros_env, "_home:=0,0,0")  # fixed: the pose is 1 km off
    publisher = rospy.Publisher("/phantom/pose", PoseStamped, queue_size=1)
    try:

        def push():
            pose = PoseStamped()
            pose.header.stamp = rospy.Time.now()
            pose.pose.position.z = -1000.0  # pushing the stylus away: forward (+y)
            publisher.publish(pose)

        def flying():
            push()
            return len(recorder.state) > 5 and columns(recorder.state)["fault"][-1] == 0

        assert wait_for(flying, 30), "the generator never flew"
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            push()
            time.sleep(0.02)
    finally:
        for node in (uav, generator):
            stop(node)
        publisher.unregister()
        recorder.close()
    reach = SCENARIO.device.max_command_speed(M)
    speeds = [np.hypot(m.linear.x, m.linear.y) for _, m in recorder.cmd]
    assert speeds and max(speeds) <= reach * (1 + 1e-9)
    assert max(speeds) > 0.5 * reach  # flown at the device's reach


def safeteleop_nodes(env):
    listed = subprocess.run(
        ["rosnode", "list"], env=env, capture_output=True, text=True, timeout=20
    )
    return sorted(
        n
        for n in listed.stdout.split()
        if n.startswith("/safeteleop_") and "test_listener" not in n
    )


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_signalling_only_the_launcher_stops_every_node_it_started(ros_env, signum):
    launch = start_cli("ros", "launch", env=ros_env)
    try:
        assert wait_for(lambda: len(safeteleop_nodes(ros_env)) == 3, 60), safeteleop_nodes(ros_env)
        launch.send_signal(signum)  # the launcher alone, not its group
        code = launch.wait(timeout=90)
    finally:
        output = stop(launch)
    assert code == 128 + signum, output[-2000:]
    assert safeteleop_nodes(ros_env) == []
    left = subprocess.run(
        ["pgrep", "-f", "safeteleop(.apps.cli)? ros (generator|uav|operator)"],
        capture_output=True,
        text=True,
    )
    assert left.stdout.strip() == "", left.stdout


def no_master_env(ros_env):
    return dict(ros_env, ROS_MASTER_URI=f"http://127.0.0.1:{free_port()}")


@pytest.mark.parametrize(
    "argv",
    [
        ["ros", "generator"],
        ["ros", "uav"],
        ["ros", "operator"],
        ["fly", "--input", "ros", "--port", "0"],
    ],
    ids=["generator", "uav", "operator", "fly"],
)
def test_without_a_master_a_node_gives_up_with_one_line(ros_env, argv, tmp_path):
    started = time.monotonic()
    result = run_cli(*argv, cwd=tmp_path, env=no_master_env(ros_env), timeout=60)
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert "Traceback" not in result.stderr and len(lines) == 1, result.stderr
    assert "no ROS master answered" in lines[0] and "within 5 s" in lines[0]
    assert time.monotonic() - started < 30
    assert not list(tmp_path.rglob("*.part"))


def test_ctrl_c_while_waiting_for_a_master_stops_at_once(ros_env):
    node = subprocess.Popen(
        [sys.executable, "-m", "safeteleop", "ros", "generator"],
        env=no_master_env(ros_env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(3.0)  # imported, now asking the master
    node.send_signal(signal.SIGINT)
    _, err = node.communicate(timeout=10)
    assert node.returncode == 130 and "Traceback" not in err, err


def ros_md5(text, dependency_md5):
    """The MD5 sum of a message definition by the ROS 1 rule, written out independently.

    Comments and blank lines go; constants first, then each field as ``type name`` for a
    built-in type (arrays keep their brackets) or ``<md5 of the type> name`` for a message.
    """
    import hashlib

    lines = []
    for raw in text.splitlines():
        line = raw.split("#")[0].strip()
        if not line:
            continue
        field_type, name = line.split()
        base = field_type.split("[")[0]
        lines.append(
            f"{dependency_md5[base]} {name}" if base in dependency_md5 else f"{field_type} {name}"
        )
    return hashlib.md5("\n".join(lines).encode()).hexdigest()


VECTOR3_MD5 = ros_md5("float64 x\nfloat64 y\nfloat64 z", {})


def test_the_driver_types_have_the_drivers_md5_sums():
    from safeteleop.apps.ros.ros1.messages import DRIVER_TYPES, definition, message_class

    assert VECTOR3_MD5 == "4a842b65f413084dc2b10fb484ea7f17"  # geometry_msgs/Vector3
    for type_name in DRIVER_TYPES:
        generated = message_class(type_name)
        assert generated._type == type_name
        assert generated._md5sum == ros_md5(
            definition(type_name), {"geometry_msgs/Vector3": VECTOR3_MD5}
        )
    # As ROS computes it for omni_common's own omni_msgs/OmniFeedback.msg:
    assert message_class("omni_msgs/OmniFeedback")._md5sum == "e9083ac4fd95494e94fbb0c0f90b6c00"
    assert message_class("omni_msgs/OmniButtonEvent").__slots__ == ["grey_button", "white_button"]
    with pytest.raises(ValueError, match="type_name"):
        definition("omni_msgs/Nope")


def test_a_driver_type_crosses_a_real_master_with_its_name_and_md5(ros_env):
    import io

    rospy = ros_bridge.import_rospy()
    from safeteleop.apps.ros.ros1.messages import message_class

    feedback = message_class("omni_msgs/OmniFeedback")
    received = []
    subscriber = rospy.Subscriber("/test/force_feedback", rospy.AnyMsg, received.append)
    publisher = rospy.Publisher("/test/force_feedback", feedback, queue_size=10)
    try:

        def sent():
            message = feedback()
            message.force.x, message.force.y, message.force.z = 0.5, -1.25, 2.0
            message.position.z = 0.1
            publisher.publish(message)
            return bool(received)

        assert wait_for(sent, 20)
    finally:
        publisher.unregister()
        subscriber.unregister()
    header = received[0]._connection_header
    assert header["type"] == "omni_msgs/OmniFeedback"
    assert header["md5sum"] == "e9083ac4fd95494e94fbb0c0f90b6c00"
    buffer = io.BytesIO()
    received[0].serialize(buffer)
    decoded = feedback().deserialize(buffer.getvalue())
    assert (decoded.force.x, decoded.force.y, decoded.force.z) == (0.5, -1.25, 2.0)
    assert decoded.position.z == 0.1


class OmniStandIn:
    """The omni_common Touch driver's ROS side, written against its own message types:
    PoseStamped (metres, x right, y away from the user, z up) on /phantom/pose,
    OmniButtonEvent on /phantom/button, OmniFeedback taken on /phantom/force_feedback."""

    def __init__(self, rate_hz=1000.0, streaming=True):
        """``streaming=False``: the servo loop runs but publishes no pose until ``stream()``."""
        rospy = ros_bridge.import_rospy()
        from geometry_msgs.msg import PoseStamped

        from safeteleop.apps.ros.ros1.messages import message_class

        self.rospy = rospy
        self.Pose = PoseStamped
        self.Button = message_class("omni_msgs/OmniButtonEvent")
        self.feedback = []
        self.position = np.zeros(3)
        self.pose = rospy.Publisher("/phantom/pose", PoseStamped, queue_size=1)
        self.button = rospy.Publisher("/phantom/button", self.Button, queue_size=10)
        self.subscriber = rospy.Subscriber(
            "/phantom/force_feedback",
            message_class("omni_msgs/OmniFeedback"),
            lambda m: self.feedback.append((time.monotonic(), m)),
        )
        self.period = 1.0 / rate_hz
        self.publishing = True
        self.streaming = threading.Event()
        if streaming:
            self.streaming.set()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):  # the driver's servo loop: a pose every period, on deadlines
        deadline = time.monotonic()
        while self.publishing:
            pose = self.Pose()
            pose.header.stamp = self.rospy.Time.now()
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = self.position
            pose.pose.orientation.w = 1.0
            if self.streaming.is_set():
                self.pose.publish(pose)
            deadline += self.period
            time.sleep(max(0.0, deadline - time.monotonic()))

    def stream(self):
        self.streaming.set()

    def press(self, grey=0, white=0):
        self.button.publish(self.Button(grey_button=grey, white_button=white))

    def close(self):
        self.publishing = False
        self.thread.join(timeout=5)
        for handle in (self.pose, self.button, self.subscriber):
            handle.unregister()


def test_the_omni_preset_speaks_the_touch_drivers_topics_and_buttons(ros_env):
    from safeteleop.apps.ros.ros1.messages import message_class

    # One process has one type per topic: the recorder listens as the driver does.
    recorder = Recorder(force_type=message_class("omni_msgs/OmniFeedback"))
    touch = OmniStandIn()
    uav = start("uav", ros_env)
    generator = start("generator", ros_env, "--device", "omni")
    try:

        def flying():
            return len(recorder.state) > 5 and columns(recorder.state)["fault"][-1] == 0

        assert wait_for(flying, 30), "the generator never flew with the omni preset"
        touch.position = np.array([0.0, 0.02, 0.0])  # 2 cm away from the user
        assert wait_for(lambda: columns(recorder.state)["p"][-1, 1] > 0.3, 20), (
            "a push away from the user did not fly the UAV forward"
        )
        assert touch.feedback, "no OmniFeedback reached the driver"
        _, last = touch.feedback[-1]
        assert last._type == "omni_msgs/OmniFeedback"
        assert (last.position.x, last.position.y, last.position.z) == (0.0, 0.02, 0.0)
        assert columns(recorder.state)["x2d"][-1, 1] > 0.1
        touch.press(white=1)  # clutch: command zero
        assert wait_for(lambda: np.allclose(columns(recorder.state)["x2d"][-1], 0.0), 5)
        touch.position = np.array([0.0, 0.05, 0.0])  # re-centre while held
        time.sleep(0.3)  # (the poses arrive)
        touch.press(white=0)  # let go: the new home
        time.sleep(0.5)
        assert np.allclose(columns(recorder.state)["x2d"][-1], 0.0)
        touch.publishing = False  # the driver stops: a fault
        assert wait_for(lambda: int(columns(recorder.state)["fault"][-1]) & 2, 5)
        touch.publishing = True
        touch.thread = threading.Thread(target=touch._run, daemon=True)
        touch.thread.start()
        assert wait_for(lambda: columns(recorder.state)["fault"][-1] == 16, 5)  # not armed
        touch.press(grey=1)  # the grey button re-arms
        touch.press(grey=0)
        assert wait_for(lambda: columns(recorder.state)["fault"][-1] == 0, 5)
    finally:
        for node in (uav, generator):
            stop(node)
        touch.close()
        recorder.close()


def expected_forces(states, device_profile, W, per_control):
    """The force stream the device's output stage renders for the recorded control steps."""
    from safeteleop.loop.device import ForceOutput

    output = ForceOutput(device_profile, W.shape[0])
    data = columns(states)
    stream = []
    for F, fault in zip(data["F"], data["fault"], strict=True):
        enabled = fault == 0
        output.hold(device_profile.device_force(F) if enabled else None, enabled)
        stream.extend(W.T @ output.tick() for _ in range(per_control))
    return np.array(stream)


def test_the_force_reaches_the_driver_at_1_khz_through_the_output_stage(ros_env):
    """The omni driver's servo loop gets every tick of ForceOutput, as in simulation."""
    from safeteleop.apps.ros.ros1.messages import message_class

    recorder = Recorder(force_type=message_class("omni_msgs/OmniFeedback"))
    touch = OmniStandIn(rate_hz=1000.0, streaming=False)
    uav = start("uav", ros_env)
    generator = start(
        "generator", ros_env, "--device", "omni", "--method", "l2", "--k", "2", "--E-max", "0.05"
    )
    try:
        # no pose yet: the generator is faulted (stale input) and the recorder, once it
        # hears that, holds the output stage's history from before it was switched on
        assert wait_for(lambda: len(recorder.state) > 2, 30), "the generator published no state"
        touch.stream()

        def flying():
            return len(recorder.state) > 5 and columns(recorder.state)["fault"][-1] == 0

        assert wait_for(flying, 30), "the generator never flew with the omni preset"
        touch.position = np.array([0.0, 0.03, 0.0])  # towards the wall, 3 cm

        def warned():
            last = columns(recorder.state)
            if last["fault"][-1] == NOT_ARMED:  # this process starved past stale_pose_s:
                touch.position = np.zeros(3)  # re-arm as a person would, the stylus
                time.sleep(0.1)  # brought to rest first (a re-arm needs it at rest)
                touch.press(grey=1)
                touch.press(grey=0)
                time.sleep(0.2)
                touch.position = np.array([0.0, 0.03, 0.0])
            return np.abs(last["F"][-1]).max() > 0.2

        assert wait_for(warned, 30), (
            f"no force near the wall: faults {sorted(set(columns(recorder.state)['fault']))}"
        )
        time.sleep(2.0)
        window_end = time.monotonic()
    finally:
        stop(generator)
        stop(uav)
        touch.close()
        recorder.close()
    times = np.array([t for t, _ in touch.feedback])
    recent = times[times > window_end - 2.0]
    rate = best_rate_hz(recent)
    assert rate >= 900.0, f"the force stream reached the driver at {rate:.0f} Hz"
    profile = SCENARIO.device
    per_control = round(SCENARIO.dt * profile.servo_rate_hz)
    assert columns(recorder.state)["fault"][0] != 0  # recorded from before the output was on
    expected = expected_forces(recorder.state, profile, np.eye(3)[:M], per_control)
    last_state = recorder.state[-1][0] - 0.1
    received = [
        np.array([m.force.x, m.force.y, m.force.z]) for t, m in touch.feedback if t <= last_state
    ]
    j = matched = 0
    for force in received:  # every force received is the next tick's, or a later one's
        while j < len(expected) and np.max(np.abs(expected[j] - force)) > 1e-9:
            j += 1
        assert j < len(expected), f"a force the output stage never rendered: {force}"
        matched += bool(np.any(force != 0.0))
        j += 1
    assert matched > 1000  # of them, non-zero forces: the ramp and the wall
    assert (
        np.max(np.abs(np.diff(expected, axis=0)))
        <= profile.force_rate_n_per_s * profile.servo_period * (1 + 1e-9) + 1e-12
    )  # the rate limit, tick by tick


def test_a_mavros_uav_flies_to_the_wall_in_its_enu_frame_on_streamed_setpoints(ros_env):
    """PX4 through MAVROS, played by ``ros uav --uav mavros``: the scenario sits at an
    origin and a yaw in ENU, the vehicle heads elsewhere (its odom twist is in base_link)."""
    from scipy.spatial.transform import Rotation

    rospy = ros_bridge.import_rospy()
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from nav_msgs.msg import Odometry

    origin, yaw_deg = np.array([12.0, -7.0, 1.5]), 35.0
    frame = ["_frame_origin:=12,-7,1.5", f"_frame_yaw_deg:={yaw_deg}"]
    seen = {"setpoint": [], "pose": [], "odom": [], "velocity": []}
    listeners = [
        rospy.Subscriber(topic, kind, lambda m, key=key: seen[key].append((time.monotonic(), m)))
        for key, topic, kind in (
            ("setpoint", "/mavros/setpoint_velocity/cmd_vel", TwistStamped),
            ("pose", "/mavros/local_position/pose", PoseStamped),
            ("odom", "/mavros/local_position/odom", Odometry),
            ("velocity", "/mavros/local_position/velocity_local", TwistStamped),
        )
    ]
    recorder = Recorder()
    uav = start("uav", ros_env, "--uav", "mavros", *frame, "_heading_deg:=70")
    operator = start("operator", ros_env)
    generator = start(
        "generator", ros_env, "--uav", "mavros", "--method", "l2", *frame, "_setpoint_rate_hz:=40"
    )
    try:

        def at_the_wall():
            return len(recorder.state) > 5 and columns(recorder.state)["p"][:, 1].max() > 3.0

        assert wait_for(at_the_wall, 45), "the MAVROS UAV never approached the wall"
        time.sleep(3.0)  # held against the wall
        window_end = time.monotonic()
        stop(uav)  # the autopilot's link is lost
        time.sleep(0.6)
        count = len(seen["setpoint"])
        time.sleep(1.0)
        after_loss = len(seen["setpoint"]) - count
        stale = columns(recorder.state)["fault"][-1]
    finally:
        for node in (uav, operator, generator):
            stop(node)
        for listener in listeners:
            listener.unregister()
        recorder.close()
    # The rate the generator published at, from the setpoints' own stamps (arrival times
    # here bunch up whenever this test's process is descheduled).
    times = np.array([t for t, _ in seen["setpoint"]])
    stamps = np.array([m.header.stamp.to_sec() for _, m in seen["setpoint"]])
    recent = stamps[(times > window_end - 2.0) & (times <= window_end)]
    rate = (len(recent) - 1) / (recent[-1] - recent[0])
    assert 36.0 <= rate <= 44.0, f"setpoints at {rate:.1f} Hz, configured 40"
    assert {m.header.frame_id for _, m in seen["setpoint"]} == {"map"}
    assert after_loss == 0 and int(stale) & 1, "setpoints went on with the state stale"
    # The flight in the scenario frame, from ENU by this test's own rotation.
    turn = Rotation.from_euler("z", yaw_deg, degrees=True)
    enu = np.array(
        [[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in seen["pose"]]
    )
    scenario_p = turn.inv().apply(enu - origin)
    h = 4.0 - scenario_p[:, 1]  # the paper's wall, y = 4
    assert scenario_p[:, 1].max() > 3.0 and h.min() > 0.0, h.min()
    np.testing.assert_allclose(scenario_p[:, 2], 0.0, atol=1e-9)  # a 2-D scenario: level
    # Each setpoint is a command of the law (a state message's x2d), turned into ENU.
    x2d = columns(recorder.state)["x2d"]
    first_state = recorder.state[0][0] + 0.2
    commanded = np.array(
        [
            turn.inv().apply([m.twist.linear.x, m.twist.linear.y, m.twist.linear.z])
            for t, m in seen["setpoint"]
            if t > first_state
        ]
    )
    assert np.abs(commanded[:, 2]).max() < 1e-9
    distance = np.abs(commanded[:, None, :M] - x2d[None, :, :]).max(axis=2).min(axis=1)
    assert distance.max() < 1e-9, distance.max()
    speeds = np.linalg.norm(commanded, axis=1)
    assert (speeds > 0.1).sum() > 20
    assert speeds.max() <= SCENARIO.device.max_command_speed(M) * (1 + 1e-9)
    # MAVROS's odom carries its twist in base_link: read by its child frame, it is ENU's.
    from safeteleop.apps.ros.uavs import odometry_velocity

    _, odom = seen["odom"][-1]
    assert odom.child_frame_id == "base_link"
    _, velocity = seen["velocity"][-1]
    np.testing.assert_allclose(
        odometry_velocity(odom),
        [velocity.twist.linear.x, velocity.twist.linear.y, velocity.twist.linear.z],
        atol=0.05,
    )


def test_fly_with_a_touch_over_ros_gets_its_home_buttons_and_a_1_khz_force(ros_env, tmp_path):
    """``fly --input ros --device omni``: the same stylus handling as the generator node."""
    from safeteleop.io.recording import read_log

    touch = OmniStandIn(rate_hz=1000.0)
    touch.position = np.array([0.012, -0.02, 0.035])  # resting away from the origin
    fly = start_cli(
        "fly",
        "--input",
        "ros",
        "--device",
        "omni",
        "--port",
        "0",
        "--duration",
        "14",
        "--out",
        str(tmp_path),
        env=ros_env,
        text=True,
    )
    try:
        assert wait_for(lambda: len(touch.feedback) > 2000, 30), "no force reached the Touch"
        time.sleep(1.0)  # at rest: armed, no command
        touch.position = touch.position + [0.0, 0.02, 0.0]  # 2 cm away from the user
        time.sleep(3.0)
        t0 = time.monotonic()
        touch.press(white=1)  # clutch: the UAV stops
        time.sleep(2.0)
        touch.press(white=0)
        window = [t for t, _ in touch.feedback if t0 - 2.0 < t <= t0]
        out, _ = fly.communicate(timeout=40)
    finally:
        stop(fly)
        touch.close()
    assert fly.returncode == 0, out
    rate = best_rate_hz(window)
    assert rate >= 900.0, f"the live loop's force reached the Touch at {rate:.0f} Hz"
    assert all(m._type == "omni_msgs/OmniFeedback" for _, m in touch.feedback[-10:])
    messages, _ = read_log(next(tmp_path.glob("flight-*.mcap")))
    control = messages["/control"]
    x2d = np.array([c["x2d"] for c in control])
    p = np.array([c["p"] for c in control])
    t = np.array([c["t"] for c in control])
    assert p[:, 1].max() > 0.3, "a push away from the user did not fly the UAV forward"
    moving = np.linalg.norm(x2d, axis=1) > 0.05
    assert moving.any() and not moving[:10].any()  # the rest pose was the home
    assert np.allclose(x2d[-20:], 0.0), "the clutch did not stop the command"
    assert t[-1] > 10.0


def test_a_bad_uav_state_never_commands_more_than_the_device(tmp_path):
    """The issue's attack over ROS 1: no stand-in UAV, a node of its own that claims
    ``twist.linear.y`` = −1000 m/s, then 1e300, then a position 1 km inside the wall, with
    the stylus at rest and shared autonomy: every ``cmd_vel`` within the device's command,
    zero while the state is implausible, and the fault named. On a master of its own: in
    CI a UAV of an earlier test, still shutting down on the module's master, once sent
    its state (9.44 m inside the wall) before the attacker did."""
    answers = tmp_path / "answers.json"
    with own_master(tmp_path / "ros_home", PYTHONUNBUFFERED="1") as env:
        generator = start("generator", env, *SHARED_L2)
        try:
            attacker = subprocess.run(
                [sys.executable, "-m", "tests.ros1_bad_state", str(answers)],
                env=env,
                capture_output=True,
                text=True,
                timeout=120,
                cwd=Path(__file__).parents[2],
            )
        finally:
            log = stop(generator)
    assert attacker.returncode == 0, attacker.stderr
    seen = json.loads(answers.read_text())
    assert seen["calm"] > 10, "the generator's state never flowed"
    speeds_at = [tuple(pair) for pair in seen["commands"]]
    assert_no_fast_command(speeds_at, seen["marks"], SCENARIO.device.max_command_speed(2), log)
    assert any(bits & 64 for bits in seen["faults"]), sorted(set(seen["faults"]))
