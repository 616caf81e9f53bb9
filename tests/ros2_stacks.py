"""The autopilots' side of the ROS 2 bridge, each with its own message types and QoS.

The types are the stacks' own ``.msg`` definitions, transcribed from their published field
lists (px4_msgs at MESSAGE_VERSION 0, crazyswarm2's crazyflie_interfaces) and parsed by
``rosbags`` into :data:`tests.ros2_standins.STORE` — nothing from safeteleop's ROS 2
module. Each stand-in is a velocity-controlled UAV like :class:`~tests.ros2_standins.StandInUav`
(it holds u = (v_cmd − v)/dt) that speaks one stack: PX4's uXRCE-DDS bridge (NED, µs, a
setpoint followed only under a fresh velocity heartbeat, ``/fmu/out`` best effort and
transient local), ArduPilot's AP_DDS (``/ap/cmd_vel`` in ``map`` only, pose and twist
best effort) and crazyswarm2 (``VelocityWorld``, the pose alone, at 100 Hz or, as its
default logging does, 10 Hz: ``publish_hz``). ``silent`` holds its state back (a lost
link); every setpoint is kept with its arrival time.
"""

import math
import threading
import time

import numpy as np
from cyclonedds.core import Policy, Qos
from rosbags.typesys import get_types_from_msg

from tests.ros2_standins import DEFAULT, SENSOR_DATA, STORE, VelocityLoop, ros2_type, stamp
from tests.stack_msgs import DEFINITIONS

for _name, _text in DEFINITIONS.items():
    STORE.register(get_types_from_msg(_text, _name))

#: How PX4's bridge publishes /fmu/out and reads /fmu/in.
PX4_OUT = Qos(
    Policy.Reliability.BestEffort,
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(1),
    Policy.DataRepresentation(use_cdrv0_representation=True),
)
PX4_IN = SENSOR_DATA
ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class StandInStack(VelocityLoop):
    """A velocity-controlled UAV of one stack (see the module docstring); ENU inside."""

    def __init__(self, dds, dt=0.05, rate_hz=100.0, start=(0.0, 0.0, 0.0), publish_hz=None):
        super().__init__(1.0 / rate_hz)
        self.per_publish = 1 if publish_hz is None else round(rate_hz / publish_hz)
        self.dt = dt
        self.lock = threading.Lock()
        self.p, self.v, self.u = np.array(start, dtype=float), np.zeros(3), np.zeros(3)
        self.command = (None, np.zeros(3))
        self.setpoints = []  # (arrival, message)
        self.states = []  # (time, p (ENU)) as published
        self.silent = False
        self.ticks, self.per_control = 0, round(dt * rate_hz)
        self.started_ns = time.time_ns()  # the state's clock: capture times, as a mocap's
        self.captured = self.started_ns

    def take(self, message, velocity_enu):
        self.setpoints.append((time.monotonic(), message))
        if self.follows(message):
            self.command = (time.monotonic(), np.asarray(velocity_enu, dtype=float))

    def follows(self, message):
        return True

    def step(self):
        with self.lock:
            if self.ticks % self.per_control == 0:
                self.track()
            self.integrate()
            p, v = self.p.copy(), self.v.copy()
            self.captured = self.started_ns + round(self.ticks * self.period * 1e9)
        if not self.silent and self.ticks % self.per_publish == 0:
            self.publish(p, v)
            self.states.append((time.monotonic(), p))


class StandInPx4(StandInStack):
    """PX4 through its uXRCE-DDS bridge: a setpoint is flown only while a velocity
    heartbeat (``OffboardControlMode``) has come within 0.5 s, as in OFFBOARD."""

    def __init__(self, dds, **options):
        super().__init__(dds, **options)
        self.heartbeats = []
        self.odometry = dds.writer(
            "/fmu/out/vehicle_odometry", "px4_msgs/msg/VehicleOdometry", PX4_OUT
        )
        dds.reader(
            "/fmu/in/trajectory_setpoint",
            "px4_msgs/msg/TrajectorySetpoint",
            lambda m: self.take(m, ENU_NED @ np.asarray(m.velocity, dtype=float)),
            PX4_IN,
        )
        dds.reader(
            "/fmu/in/offboard_control_mode",
            "px4_msgs/msg/OffboardControlMode",
            lambda m: self.heartbeats.append((time.monotonic(), m)),
            PX4_IN,
        )

    def follows(self, message):
        if not self.heartbeats:
            return False
        arrival, mode = self.heartbeats[-1]
        return time.monotonic() - arrival < 0.5 and mode.velocity and not mode.position

    def publish(self, p, v):
        odometry = ros2_type("px4_msgs/msg/VehicleOdometry")()
        odometry.timestamp = odometry.timestamp_sample = time.time_ns() // 1000
        odometry.pose_frame = 1
        odometry.position = list(ENU_NED @ p)
        odometry.q = [1.0, 0.0, 0.0, 0.0]  # heading north: its body x along NED x
        odometry.velocity_frame = 1
        odometry.velocity = list(ENU_NED @ v)
        odometry.angular_velocity = [0.0, 0.0, 0.0]
        odometry.position_variance = [0.01] * 3
        odometry.orientation_variance = [0.01] * 3
        odometry.velocity_variance = [0.01] * 3
        odometry.quality = 100
        self.odometry.write(odometry)


class StandInArdupilot(StandInStack):
    """ArduPilot's AP_DDS: ``/ap/cmd_vel`` followed only in ``map`` (or ``base_link``)."""

    def __init__(self, dds, **options):
        super().__init__(dds, **options)
        self.pose = dds.writer("/ap/pose/filtered", "geometry_msgs/msg/PoseStamped", SENSOR_DATA)
        self.twist = dds.writer("/ap/twist/filtered", "geometry_msgs/msg/TwistStamped", SENSOR_DATA)
        dds.reader(
            "/ap/cmd_vel",
            "geometry_msgs/msg/TwistStamped",
            lambda m: self.take(m, [m.twist.linear.x, m.twist.linear.y, m.twist.linear.z]),
            DEFAULT,
        )

    def follows(self, message):
        return message.header.frame_id == "map"

    def publish(self, p, v):
        pose = ros2_type("geometry_msgs/msg/PoseStamped")()
        pose.header.stamp, pose.header.frame_id = stamp(), "map"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
        pose.pose.orientation.w = 1.0
        self.pose.write(pose)
        twist = ros2_type("geometry_msgs/msg/TwistStamped")()
        twist.header.stamp, twist.header.frame_id = pose.header.stamp, "map"
        twist.twist.linear.x, twist.twist.linear.y, twist.twist.linear.z = v
        self.twist.write(twist)


class StandInCrazyflie(StandInStack):
    """crazyswarm2's server for robot ``name``: VelocityWorld in, the pose alone out."""

    def __init__(self, dds, name="cf1", **options):
        super().__init__(dds, **options)
        self.pose = dds.writer(f"/{name}/pose", "geometry_msgs/msg/PoseStamped", SENSOR_DATA)
        dds.reader(
            f"/{name}/cmd_velocity_world",
            "crazyflie_interfaces/msg/VelocityWorld",
            lambda m: self.take(m, [m.vel.x, m.vel.y, m.vel.z]),
            DEFAULT,
        )

    def publish(self, p, v):
        pose = ros2_type("geometry_msgs/msg/PoseStamped")()
        pose.header.stamp = ros2_type("builtin_interfaces/msg/Time")(
            sec=self.captured // 10**9, nanosec=self.captured % 10**9
        )
        pose.header.frame_id = "world"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
        pose.pose.orientation.w = 1.0
        self.pose.write(pose)


def setpoint_velocity(stack, message):
    """The ENU velocity of a setpoint ``message`` of ``stack``."""
    if stack == "px4":
        return ENU_NED @ np.asarray(message.velocity, dtype=float)
    if stack == "crazyflie":
        return np.array([message.vel.x, message.vel.y, message.vel.z])
    return np.array([message.twist.linear.x, message.twist.linear.y, message.twist.linear.z])


def all_nan(values):
    return all(math.isnan(v) for v in values)
