"""The ROS 2 stacks labs fly today: PX4 without MAVROS, ArduPilot, Crazyflie, a CRTK device.

The generator runs as ``safeteleop ros2 generator --uav px4|ardupilot|crazyflie`` (or
``--device crtk``) against a stand-in that speaks the stack's own types and QoS
(``tests/ros2_stacks.py``: the stacks' ``.msg`` definitions parsed by rosbags, nothing of
safeteleop's). A stylus pushed 5 cm forward must fly the UAV forward; the state held back
for 3 s must stop the setpoints (PX4: none at all; the others: zero), and they resume.
(The types safeteleop writes are checked field by field and byte for byte against the
stacks' definitions in ``test_ros2_messages.py``, with the ROS 2 core's.)
"""

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from safeteleop.config.scenario import load_scenario
from tests.cli import start_cli
from tests.ros2_available import MARKS, MISSING
from tests.ros_state import state_columns
from tests.waiting import best_rate_hz, wait_for
from tests.waiting import stop_group as stop

pytestmark = MARKS

if not MISSING:
    from tests import ros2_stacks as stacks
    from tests import ros2_standins as ros2

SCENARIO = load_scenario()
ARTIFACTS = Path(__file__).parents[1] / "artifacts"
FLAGS = ("--method", "l2", "--k", "1.6", "--E-max", "0.1", "--energy-rate", "sampled")


def fly_against(stack, env, dds, recorder, **options):
    """Start the generator for ``stack`` with a stand-in of it and a pushed stylus."""
    push = ros2.Push(0.05, 2.0)
    device = ros2.StandInDevice(dds, push, **options.pop("device", {}))
    uav = {
        "px4": stacks.StandInPx4,
        "ardupilot": stacks.StandInArdupilot,
        "crazyflie": stacks.StandInCrazyflie,
    }[stack](dds, dt=SCENARIO.dt, **options.pop("uav", {}))
    generator = start_cli(
        "ros2", "generator", "--uav", stack, *FLAGS, *options.pop("argv", ()), env=env
    )
    device.start()
    uav.start()
    return device, uav, generator, push


@pytest.mark.parametrize(
    "stack, options",
    [
        ("px4", {}),
        ("ardupilot", {}),
        ("crazyflie", {}),
        ("crazyflie", {"publish_hz": 10.0}),  # crazyswarm2's default pose log
    ],
    ids=["px4", "ardupilot", "crazyflie", "crazyflie-10hz"],
)
def test_a_push_flies_the_stack_forward_and_a_silent_state_stops_its_setpoints(
    domain, dds, stack, options
):
    _, env = domain
    recorder = ros2.Recorder(dds)
    device, uav, generator, push = fly_against(stack, env, dds, recorder, uav=dict(options))
    try:
        assert wait_for(lambda: len(recorder.state) > 5, 60), "the generator never came up"
        start = uav.states[-1][1].copy()
        push.begin()
        assert wait_for(lambda: uav.states[-1][1][1] > start[1] + 1.0, 30), (
            f"no flight forward: {uav.states[-1][1]} from {start}"
        )
        flown = np.array([p for _, p in uav.states])
        time.sleep(0.5)
        uav.silent = True  # the state is held back: a lost link
        silenced = time.monotonic()
        time.sleep(3.0)
        uav.silent = False
        resumed = time.monotonic()
        assert wait_for(lambda: any(t > resumed + 0.2 for t, _ in uav.setpoints[-5:]), 10), (
            "the setpoints did not resume"
        )
        time.sleep(1.0)
    finally:
        uav.stop()
        device.stop()
        log = stop(generator)
    assert "Traceback" not in log, log[-3000:]
    assert flown[:, 1].max() >= start[1] + 1.0  # flew ≥ 1 m forward (north)
    assert np.ptp(flown[:, 2]) < 0.3, np.ptp(flown[:, 2])  # at its altitude
    times = [t for t, _ in list(uav.setpoints) if t < silenced]
    rate = best_rate_hz(times, 1.0)
    assert rate >= 19, f"setpoints at {rate:.0f} Hz"
    setpoints = list(uav.setpoints)  # as they came (the reader may still be taking)
    velocities = [stacks.setpoint_velocity(stack, m) for _, m in setpoints]
    assert all(np.all(np.isfinite(v)) for v in velocities)
    during = [
        v for (t, _), v in zip(setpoints, velocities, strict=True) if silenced + 0.7 < t < resumed
    ]
    assert all(not v.any() for v in during), "a non-zero setpoint while the state was silent"
    if stack == "px4":
        assert not during  # none at all: PX4's own offboard-loss failsafe acts
        for _, m in setpoints:  # velocity only: every other field not controlled
            assert stacks.all_nan(m.position) and stacks.all_nan(m.acceleration)
            assert stacks.all_nan(m.jerk) and math.isnan(m.yaw)
            assert m.timestamp > 1.6e15  # µs of the wall clock (after 2020)
        beats = [(t, m) for t, m in uav.heartbeats if t < silenced]
        assert best_rate_hz([t for t, _ in beats], 1.0) >= 2.5
        assert all(
            m.velocity and not (m.position or m.acceleration or m.attitude or m.body_rate)
            for _, m in beats
        )
        assert not [t for t, _ in uav.heartbeats if silenced + 0.7 < t < resumed]
    elif stack == "ardupilot":
        assert during, "ArduPilot flies its last setpoint: it must be sent zero"
        assert all(m.header.frame_id == "map" for _, m in setpoints)
    else:
        assert during
    forces = [t for t, _ in recorder.force[200:]]
    assert best_rate_hz(forces) >= 900
    force_rate = stamped_rate([m for t, m in recorder.force if t < silenced])
    report(
        stack + ("-10hz" if options else ""),
        setpoint_hz=rate,
        heartbeat_hz=best_rate_hz([t for t, _ in beats], 1.0) if stack == "px4" else None,
        forward_m=float(flown[:, 1].max() - start[1]),
        altitude_change_m=float(np.ptp(flown[:, 2])),
        setpoints_while_silent=len(during),
        force_hz=force_rate,
    )


def test_crazyflie_takes_its_robot_name(domain, dds):
    _, env = domain
    recorder = ros2.Recorder(dds)
    device, uav, generator, push = fly_against(
        "crazyflie",
        env,
        dds,
        recorder,
        uav={"name": "cf7"},
        argv=["--ros-args", "-p", "uav_name:=cf7"],
    )
    try:
        assert wait_for(lambda: len(recorder.state) > 5, 60), "the generator never came up"
        push.begin()  # the home is where the stylus rested
        assert wait_for(lambda: uav.states[-1][1][1] > 0.3, 30), uav.states[-1]
    finally:
        uav.stop()
        device.stop()
        log = stop(generator)
    assert uav.setpoints, log[-2000:]


def test_a_crtk_device_renders_the_force_and_a_push_away_commands_forward(domain, dds):
    _, env = domain
    recorder = ros2.Recorder(dds, force_topic="/arm2/servo_cf")
    push = ros2.Push(0.05, 2.0)  # away from the user: OpenHaptics −z
    device = ros2.StandInDevice(
        dds,
        push,
        pose_topic="/arm2/measured_cp",
        force_topic="/arm2/servo_cf",
    )
    uav = ros2.StandInUav(dds, dt=SCENARIO.dt)
    generator = start_cli(
        "ros2", "generator", "--device", "crtk", *FLAGS,
        "--ros-args", "-p", "device_namespace:=arm2", env=env,
    )  # fmt: skip
    device.start()
    uav.start()
    try:
        assert wait_for(lambda: len(recorder.state) > 5, 60), "the generator never came up"
        push.begin()
        assert wait_for(
            lambda: (
                len(device.felt) > 10
                and max(np.linalg.norm(ros2_force(m)) for _, m in device.felt[-2000:]) > 0.05
            ),
            60,
        ), "no force felt near the wall"
        forward = max(m.linear.y for _, m in recorder.cmd)
        rate = best_rate_hz([t for t, _ in device.felt[200:]])
        mean_rate = stamped_rate([m for _, m in device.felt[200:]])
        device.stop()  # the device goes silent
        time.sleep(1.5)
        # The driver is back, the stylus at rest: a re-arm, and the loop flies again.
        again = {"push": False}
        back = ros2.StandInDevice(
            dds, lambda t: (0.0, 0.0, -0.03 if again["push"] else 0.0),
            pose_topic="/arm2/measured_cp",
            force_topic="/arm2/servo_cf",
        )  # fmt: skip
        back_from = time.time()  # the wall clock of the force stamps
        back.start()
        arm = dds.writer("/safeteleop/arm", "std_msgs/msg/Empty")
        armed = wait_for(
            lambda: (
                arm.write(ros2.ros2_type("std_msgs/msg/Empty")())
                or state_columns(recorder.states(), SCENARIO.dim)["fault"][-1] == 0
            ),
            15,
        )
        rearmed = time.monotonic()
        again["push"] = True  # pushed away again: the UAV is commanded forward again
        flies_again = wait_for(
            lambda: any(t > rearmed and m.linear.y > 0.2 for t, m in list(recorder.cmd)), 15
        )
        back.stop()
    finally:
        uav.stop()
        log = stop(generator)
    assert armed, "not re-armed after the device came back"
    assert flies_again, "no forward command after the re-arm"
    assert forward > 0.3, forward  # a push away from the user flies forward
    assert rate >= 800, f"servo_cf at {rate:.0f} Hz"
    # Timed by the forces' own stamps (the generator's clock when it sent them; arrival
    # here bunches up when this process is descheduled): 0.5 s stale, 0.2 s ramp, a margin.
    quiet = [
        m
        for _, m in list(recorder.force)
        if device.last_stamp + 0.8 < ros2.seconds(m.header.stamp) < back_from
    ]
    assert quiet and all(not ros2_force(m).any() for m in quiet), log[-2000:]
    report(
        "crtk", servo_cf_hz=mean_rate, forward_m_s=float(forward), zero_forces_after_loss=len(quiet)
    )


def stamped_rate(messages):
    """The mean rate of stamped messages by their own stamps (sent, not arrived), Hz."""
    stamps = sorted(ros2.seconds(m.header.stamp) for m in messages)
    return (len(stamps) - 1) / (stamps[-1] - stamps[0])


def report(name, **figures):
    """Keep one test's figures in ``tests/artifacts/ros2_stacks.json`` (for the notes)."""
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / "ros2_stacks.json"
    kept = json.loads(path.read_text()) if path.exists() else {}
    kept[name] = {key: round(value, 3) if isinstance(value, float) else value
                  for key, value in figures.items()}  # fmt: skip
    path.write_text(json.dumps(kept, indent=1))


def ros2_force(message):
    force = message.wrench.force
    return np.array([force.x, force.y, force.z])
