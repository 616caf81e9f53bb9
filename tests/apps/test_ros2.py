"""The ROS 2 bridge over DDS: the three nodes as processes, a ROS 2 system's side beside them.

The device, UAV and recorder on the test's side are written directly against Cyclone DDS
with types made from ROS 2 Humble's definitions (``tests/ros2_standins.py``), so what the
nodes put on the wire is what a ROS 2 system reads. Each test has its own ROS_DOMAIN_ID,
and everything stays on the loopback (ROS_LOCALHOST_ONLY=1).
"""

import contextlib
import signal
import subprocess
import time
import types

import numpy as np
import pytest

from safeteleop.apps.ros.watchdogs import NOT_ARMED
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario
from tests.cli import run_cli, start_cli
from tests.ros2_available import MARKS, MISSING
from tests.ros_state import (
    CALM_STATE,
    SHARED_L2,
    assert_no_fast_command,
    replay_shared_autonomy,
    send_bad_states,
    state_columns,
)
from tests.waiting import best_rate_hz, wait_for
from tests.waiting import stop_group as stop

pytestmark = MARKS

if not MISSING:
    from tests import ros2_standins as ros2

SCENARIO = load_scenario()
M = SCENARIO.dim
WALL_Y = 4.0
DT = SCENARIO.dt


def start(env, kind, *args):
    return start_cli("ros2", kind, *args, env=env)


def columns(data):
    return state_columns(data, M)


def force_of(message):
    return np.array([message.wrench.force.x, message.wrench.force.y, message.wrench.force.z])


def assert_equal_to_the_in_process_generator(data, **law):
    """Each control step's force, recomputed here from the inputs the node published."""
    ok = data["fault"] == 0
    assert ok.sum() > 20, f"only {ok.sum()} flying control steps"
    generator = condition_for("l2", **law).law.create(SCENARIO.barriers, SCENARIO.dt, SCENARIO.K)
    first = int(np.argmax(ok))
    compared = 0
    for i in range(first, len(ok)):
        if not ok[i]:
            continue
        F = generator.step(data["p"][i], data["v"][i], data["x2d"][i])
        np.testing.assert_allclose(F, data["F"][i], rtol=0, atol=1e-9)
        compared += 1
    return compared


@contextlib.contextmanager
def pushed_generator(env, dds, recorder, push_m, ramp_s, flags, **uav_options):
    """The generator (``flags``) between a stand-in device and a stand-in UAV, flying.

    The device rests at the home until the generator is up, then is pushed ``push_m``
    away from the person (device −z) over ``ramp_s`` seconds, which flies forward (+y).
    Yields a namespace of the ``device`` and the ``uav``; once the block is left (both
    stopped, the generator too) its ``log`` is the generator's output.
    """
    push = ros2.Push(push_m, ramp_s)
    device = ros2.StandInDevice(dds, push)
    uav = ros2.StandInUav(dds, dt=DT, **uav_options)
    generator = start(env, "generator", *flags)
    device.start()
    uav.start()
    loop = types.SimpleNamespace(device=device, uav=uav, log=None)
    try:
        assert wait_for(lambda: len(recorder.state) > 5, 60), "the generator never came up"
        push.begin()
        yield loop
    finally:
        uav.stop()
        device.stop()
        loop.log = stop(generator)


def test_the_three_ros2_nodes_close_the_loop_as_over_ros1(domain, dds):
    """uav, operator and generator (L2) as processes: the force stream runs at the Touch's
    1 kHz, the UAV approaches the wall and stops short, and every force equals the
    in-process generator's on the inputs the node recorded."""
    _, env = domain
    recorder = ros2.Recorder(dds)
    # The generator first: its home is the first pose, where the operator rests at start.
    nodes = [start(env, "generator", "--method", "l2", "--k", "1", "--E-max", "0.05")]
    try:
        assert wait_for(lambda: recorder.state, 60), "the generator never came up"
        nodes += [start(env, "uav"), start(env, "operator")]

        def stopped_at_the_wall():
            data = recorder.states()
            if len(data) < 20:
                return False
            cols = columns(data)
            return cols["p"][:, 1].max() > 2.5 and cols["t"][-1] > 16.0

        reached = wait_for(stopped_at_the_wall, 60)
    finally:
        logs = [stop(node) for node in nodes]
    assert reached, (
        f"the loop did not reach the wall region: {len(recorder.state)} "
        f"states, {len(recorder.force)} forces",
        logs,
    )
    data = columns(recorder.states())
    assert data["p"][:, 1].max() > 2.5, logs  # flew towards the wall
    assert data["p"][:, 1].max() < WALL_Y  # and stopped short of it
    assert np.linalg.norm(data["F"], axis=1).max() > 0.1  # the warning force appeared
    rate = best_rate_hz([t for t, _ in recorder.force[1000:]])
    assert rate > 900, f"force stream at {rate:.0f} Hz"
    assert max(np.linalg.norm(force_of(m)) for _, m in recorder.force) > 0.03
    assert assert_equal_to_the_in_process_generator(data, k=1.0, E_max=0.05) > 100
    assert all("Traceback" not in log for log in logs), logs


def test_a_stand_in_device_and_uav_fly_the_generator_and_device_loss_zeroes_the_force(domain, dds):
    """The generator between a Touch-like driver and a velocity-controlled UAV written
    against Cyclone DDS: the loop flies, forces match the in-process generator, and when
    the driver goes silent the force is zero within the watchdog time and stays zero."""
    _, env = domain
    recorder = ros2.Recorder(dds)
    flags = ("--method", "l2", "--k", "1.6", "--E-max", "0.1", "--energy-rate", "sampled")
    with pushed_generator(env, dds, recorder, 0.05, 2.0, flags) as loop:  # pushed 5 cm
        device = loop.device

        def warned():
            data = recorder.states()
            return len(data) > 20 and np.linalg.norm(columns(data)["F"], axis=1).max() > 0.05

        assert wait_for(warned, 60), "no warning force near the wall"
        time.sleep(0.5)
        rate = best_rate_hz([t for t, _ in recorder.force[500:]])
        assert rate > 900, f"force stream at {rate:.0f} Hz"
        # Felt: the driver receives the warning (the stylus stays pushed at the wall, so it
        # lasts); waited for, since the output stage ramps and rate-limits the force and a
        # loaded machine delays when the generator's warning reaches the driver.
        assert wait_for(
            lambda: max(np.linalg.norm(force_of(m)) for _, m in list(device.felt)) > 0.03, 10
        ), "the driver never felt the warning"
        device.stop()
        lost = device.last_sent
        policy = SCENARIO.faults
        budget = policy.stale_input_s + DT + SCENARIO.device.force_ramp_s + 0.05
        assert wait_for(lambda: int(columns(recorder.states())["fault"][-1]) & 2, 5)
        time.sleep(budget + 0.5)
        # Timed by the messages' own stamps (the generator's clock when it sent the force;
        # arrival here bunches up whenever this process is descheduled).
        sent = [(ros2.seconds(m.header.stamp), force_of(m)) for _, m in recorder.force]
        after = [(t, f) for t, f in sent if t > device.last_stamp]
        # The driver is back, the stylus at home: the input waits for a re-arm.
        back = ros2.StandInDevice(dds, lambda t: (0.0, 0.0, 0.0))
        back.start()
        assert wait_for(lambda: columns(recorder.states())["fault"][-1] == NOT_ARMED, 10), (
            "fresh input must wait for a re-arm"
        )
        arm = dds.writer("/safeteleop/arm", "std_msgs/msg/Empty")
        assert wait_for(
            lambda: (
                arm.write(ros2.ros2_type("std_msgs/msg/Empty")())
                or columns(recorder.states())["fault"][-1] == 0
            ),
            10,
        ), "not re-armed"
        back.stop()
    log = loop.log
    levels = [(s.level, s.message) for _, d in recorder.diagnostics for s in d.status]
    assert any(
        level == 1 and message.startswith("operator input stale") for level, message in levels
    ), levels
    assert levels[-1][0] == 0, levels
    # Zero within the budget and zero from then on. (The law itself may give a zero force
    # for a tick before the watchdog fires, so the first zero is not the moment.)
    assert after and not after[-1][1].any(), after[-1:]
    last_force = max((t for t, f in after if f.any()), default=device.last_stamp)
    assert last_force - device.last_stamp < budget, (last_force - device.last_stamp, log)
    commands = [m for t, m in recorder.cmd if t > lost + budget]
    assert commands and all(m.linear.x == m.linear.y == m.linear.z == 0 for m in commands)
    data = columns(recorder.states())
    assert (
        assert_equal_to_the_in_process_generator(data, k=1.6, E_max=0.1, energy_rate="sampled") > 20
    )
    # Once the push is complete, the command is the device map of the 5 cm displacement.
    held = (data["fault"] == 0) & (np.linalg.norm(data["x2d"], axis=1) > 0)
    full = SCENARIO.device.commanded_velocity(np.array([0.0, 0.05]))
    assert np.any(np.all(np.abs(data["x2d"][held] - full) < 1e-12, axis=1))
    assert np.all(np.linalg.norm(data["x2d"][held], axis=1) <= np.linalg.norm(full) + 1e-12)


def test_with_shared_autonomy_a_rigid_push_never_reaches_the_wall(domain, dds):
    """``--authority shared`` over DDS: the stand-in device holds a full push that ignores
    the force, and the UAV still stops short of the wall on the filtered setpoints, each
    equal to the in-process generator's on the recorded inputs.

    The UAV flies each setpoint from its arrival (it reaches it one ``dt`` later: the
    sampled plant of docs/theory/shared_autonomy.md). One that samples its setpoints on a
    clock of its own, up to a period late, is outside the theorem: measured, it crossed
    the wall by 1–9 cm under this push (see the theory's section on asynchronous UAVs)."""
    _, env = domain
    recorder = ros2.Recorder(dds)
    with pushed_generator(env, dds, recorder, 0.07, 1.0, SHARED_L2, on_arrival=True) as loop:
        uav = loop.uav
        assert wait_for(lambda: uav.p[1] > 3.0, 30), f"never near the wall: y = {uav.p[1]}"
        time.sleep(4.0)  # held against the wall
    data = columns(recorder.states())
    assert 3.0 < data["p"][:, 1].max() < WALL_Y, loop.log
    generator_here = condition_for(
        "l2", k=1.0, E_max=0.05, energy_rate="sampled", authority="shared"
    ).law.create(SCENARIO.barriers, SCENARIO.dt, SCENARIO.K)
    sent = np.array([[m.linear.x, m.linear.y] for _, m in recorder.cmd])
    acted, matched = replay_shared_autonomy(generator_here, data, sent, rtol=0)
    assert acted > 20 and matched >= 0.9 * acted, (acted, matched)


def test_a_mavros_uav_with_sensor_data_qos_and_ros_args(domain, dds):
    """MAVROS 2 publishes its state best effort (sensor data) and takes TwistStamped
    setpoints in ENU, streamed; parameters and remappings come as ROS 2 gives them."""
    _, env = domain
    recorder = ros2.Recorder(
        dds,
        force_topic="/my/force",
        cmd_type="geometry_msgs/msg/TwistStamped",
        cmd_topic="/mavros/setpoint_velocity/cmd_vel",
    )
    device = ros2.StandInDevice(
        dds, lambda t: (0.0, 0.0, -50.0), pose_topic="/my/pose", force_topic="/my/force"
    )  # millimetres, as -p scale says
    uav = ros2.StandInUav(dds, dt=DT, mavros=True)
    generator = start(
        env,
        "generator",
        "--uav",
        "mavros",
        "--ros-args",
        "-p",
        "pose_topic:=/my/pose",
        "-p",
        "scale:=0.001",
        "-p",
        "setpoint_rate_hz:=40",
        "-p",
        "home:=0,0,0",
        "-r",
        "/phantom/force_feedback:=/my/force",
    )
    device.start()
    uav.start()
    try:
        assert wait_for(lambda: uav.p[1] > 1.0, 40), "the MAVROS stand-in never flew"
        time.sleep(2.0)
    finally:
        uav.stop()
        device.stop()
        log = stop(generator)
    # Streamed at 40 Hz, as -p says (the preset's default is 50): the setpoints' own
    # stamps, interval by interval (a stand-in in this process starved past stale_odom_s
    # pauses the stream for a while, as it should).
    stamps = np.array([ros2.seconds(m.header.stamp) for _, m in recorder.cmd])
    assert len(stamps) > 100, log
    assert 36 < 1.0 / np.median(np.diff(stamps)) < 44, log
    assert recorder.cmd[-1][1].header.frame_id == "map"
    assert recorder.force, "no force on the remapped topic"
    # 50 mm away from the person at 0.001 m per unit: 5 cm forward, the device's velocity.
    expected = SCENARIO.device.commanded_velocity(np.array([0.0, 0.05]))
    sent = np.array([[m.twist.linear.x, m.twist.linear.y] for _, m in recorder.cmd])
    assert np.abs(sent - expected).max(axis=1).min() < 1e-9, (expected, sent[-5:])


@pytest.mark.parametrize("device, uav", [("generic", "generic"), ("omni", "mavros")])
def test_ros2_launch_starts_the_three_nodes_with_presets(domain, dds, device, uav):
    _, env = domain
    force_type = {
        "generic": "geometry_msgs/msg/WrenchStamped",
        "omni": "omni_msgs/msg/OmniFeedback",
    }[device]
    recorder = ros2.Recorder(dds, force_type=force_type)
    launch = start_cli("ros2", "launch", "--device", device, "--uav", uav, env=env)
    try:
        assert wait_for(
            lambda: len(recorder.state) > 40 and columns(recorder.states())["p"][:, 1].max() > 0.5,
            60,
        ), "the launched loop did not fly"
        assert wait_for(lambda: len(recorder.force) > 100, 5), "no force on the device topic"
    finally:
        log = stop(launch)
    assert launch.returncode == 130, log
    assert (
        type(recorder.force[-1][1]).__idl_typename__
        == force_type.replace("/msg/", "::msg::dds_::") + "_"
    )


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_signalling_only_the_ros2_launcher_stops_every_node(domain, dds, signum):
    _, env = domain
    recorder = ros2.Recorder(dds)
    launch = start_cli("ros2", "launch", env=env)
    try:
        assert wait_for(lambda: len(recorder.state) > 5, 60)
        launch.send_signal(signum)  # the launcher alone, not its group
        code = launch.wait(timeout=90)
    finally:
        output = stop(launch)
    assert code == 128 + signum, output[-2000:]
    left = subprocess.run(
        ["pgrep", "-f", "safeteleop ros2 (generator|uav|operator)"], capture_output=True, text=True
    )
    assert left.stdout.strip() == "", left.stdout
    # The generator's last force was zero (a driver renders the last force it is sent).
    assert not force_of(recorder.force[-1][1]).any()


def test_ros_domain_id_separates_systems(domain, dds):
    number, env = domain
    other = ros2.Dds((number + 1) % 200 + 1)
    elsewhere = ros2.Recorder(other)
    uav = start(env, "uav")
    try:
        odometry = []
        dds.reader("/uav/odom", "nav_msgs/msg/Odometry", odometry.append)
        assert wait_for(lambda: len(odometry) > 50, 30), "no odometry in the node's domain"
        seen_elsewhere = []
        other.reader("/uav/odom", "nav_msgs/msg/Odometry", seen_elsewhere.append)
        time.sleep(1.0)
    finally:
        stop(uav)
        other.close()
    assert seen_elsewhere == [] and elsewhere.state == []


@pytest.mark.parametrize("value", ["233", "-1", "x"])
def test_a_bad_ros_domain_id_is_refused_with_one_line(domain, value):
    _, env = domain
    result = run_cli("ros2", "uav", env=dict(env, ROS_DOMAIN_ID=value), timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"error: ROS_DOMAIN_ID must be a whole number in [0, 232], got {value!r}"
    ]


def test_ros_args_are_parsed_never_evaluated():
    from safeteleop.apps.ros.ros2.bridge import parse_ros_args

    parameters, remaps = parse_ros_args(
        [
            "-p",
            "scale:=0.001",
            "-p",
            "axis_map:=+x,+y,+z",
            "-p",
            "home:=[0, 0.1, 2]",
            "-p",
            "flag:=true",
            "--param",
            "n:=3",
            "-p",
            "name:='quoted'",
            "-p",
            "code:=__import__('os')",
            "-r",
            "/a:=/b",
            "--",
            "-p",
            "ignored:=1",
        ]
    )
    assert parameters == {
        "scale": 0.001,
        "axis_map": "+x,+y,+z",
        "home": [0, 0.1, 2],
        "flag": True,
        "n": 3,
        "name": "quoted",
        "code": "__import__('os')",
    }
    assert remaps == {"/a": "/b"}
    for bad in (["-p"], ["-p", "scale"], ["--params-file", "x.yaml"], ["-p", ":=1"]):
        with pytest.raises(ValueError, match="ros-args"):
            parse_ros_args(bad)


def test_fly_with_a_ros2_device_gets_its_home_and_a_1_khz_force(domain, dds, tmp_path):
    """``fly --input ros2``: the live loop's stylus and force over DDS, as over ROS 1."""
    from safeteleop.io.recording import read_log

    _, env = domain
    rest = np.array([0.012, 0.035, -0.02])  # resting away from the origin
    stylus = {"at": rest}
    device = ros2.StandInDevice(dds, lambda t: stylus["at"])
    device.start()
    fly = start_cli(
        "fly", "--input", "ros2", "--no-page", "--duration", "12", "--out", str(tmp_path), env=env
    )
    try:
        assert wait_for(lambda: len(device.felt) > 2000, 40), "no force reached the device"
        time.sleep(1.0)  # at rest: the home, no command
        stylus["at"] = rest + [0.0, 0.0, -0.03]  # 3 cm away from the person
        t0 = time.monotonic()
        time.sleep(3.0)
        window = [t for t, _ in device.felt if t0 < t <= t0 + 3.0]
        code = fly.wait(timeout=40)
    finally:
        device.stop()
        out = stop(fly)
    assert code == 0, out
    rate = best_rate_hz(window)
    assert rate >= 900.0, f"the live loop's force reached it at {rate:.0f} Hz"
    messages, _ = read_log(next(tmp_path.glob("flight-*.mcap")))
    x2d = np.array([c["x2d"] for c in messages["/control"]])
    p = np.array([c["p"] for c in messages["/control"]])
    moving = np.linalg.norm(x2d, axis=1) > 0.05
    assert moving.any() and not moving[:10].any()  # the rest pose was the home
    assert p[:, 1].max() > 0.3, "a push away from the person did not fly the UAV forward"


def test_a_bad_uav_state_over_dds_never_commands_more_than_the_device(domain, dds):
    """The issue's attack over DDS: the stylus at rest, ``--authority shared``, and an
    Odometry that claims ``twist.linear.y`` = −1000 m/s, then 1e300, then a position
    1 km inside the wall (899.95, 899.95 and 50 m/s before). Every ``cmd_vel`` stays
    within the device's command; the bad states are the safe state (zero command), the
    state topic carries the fault's bit and the log names it with its numbers."""
    _, env = domain
    recorder = ros2.Recorder(dds)
    device = ros2.StandInDevice(dds, lambda t: (0.0, 0.0, 0.0))
    odom = dds.writer("/uav/odom", "nav_msgs/msg/Odometry")

    def send(p, v):
        message = ros2.ros2_type("nav_msgs/msg/Odometry")()
        message.header.stamp, message.header.frame_id = ros2.stamp(), "world"
        message.child_frame_id = "world"
        message.pose.pose.orientation.w = 1.0
        message.pose.pose.position.x, message.pose.pose.position.y = p
        message.twist.twist.linear.x, message.twist.twist.linear.y = v
        odom.write(message)

    generator = start(env, "generator", *SHARED_L2)
    device.start()
    try:
        assert wait_for(lambda: (send(*CALM_STATE), len(recorder.state) > 10)[1], 60)
        marks = send_bad_states(send)
    finally:
        device.stop()
        log = stop(generator)
    speeds_at = [(t, np.hypot(m.linear.x, m.linear.y)) for t, m in recorder.cmd]
    assert_no_fast_command(speeds_at, marks, SCENARIO.device.max_command_speed(2), log)
    faults = columns(recorder.states())["fault"].astype(int)
    assert np.any(faults & 64), sorted(set(faults.tolist()))


def test_a_flood_of_re_arms_logs_a_line_per_change_not_per_message(domain, dds):
    # Each /safeteleop/arm message once logged a line (108,870 messages: 27,040 lines).
    _, env = domain
    recorder = ros2.Recorder(dds)
    arm = dds.writer("/safeteleop/arm", "std_msgs/msg/Empty")
    Empty = ros2.ros2_type("std_msgs/msg/Empty")
    with pushed_generator(env, dds, recorder, 0.0, 1.0, ()) as loop:
        for _ in range(2000):
            arm.write(Empty())
        time.sleep(1.0)
    lines = [line for line in loop.log.splitlines() if "arm" in line.split("generator:")[-1]]
    assert 1 <= len(lines) <= 3, lines
    assert "Traceback" not in loop.log
