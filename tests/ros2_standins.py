"""A ROS 2 system's side of the bridge, written directly against Cyclone DDS.

Nothing here goes through safeteleop's ROS 2 classes: the message types are made from
ROS 2 Humble's own definitions (``rosbags``' typestore) as Cyclone DDS ``IdlStruct``
classes with the names rmw gives them on the wire (``rt/`` topics,
``pkg::msg::dds_::Name_`` types), and the QoS are written out as ROS 2's profiles are
documented. A stand-in device publishes a stylus pose and feels the force; a stand-in
UAV integrates its velocity setpoints and publishes its state; a recorder listens.
"""

import dataclasses
import threading
import time
import types
from dataclasses import field

import numpy as np
from cyclonedds.core import (
    GuardCondition,
    InstanceState,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as idl
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from safeteleop.apps.ros.ros1 import messages as driver_messages

STORE = get_typestore(Stores.ROS2_HUMBLE)
for _name in driver_messages.DRIVER_TYPES:  # the drivers' .msg files, parsed by rosbags
    _package, _type = _name.split("/")
    STORE.register(get_types_from_msg(driver_messages.definition(_name), f"{_package}/msg/{_type}"))
PRIMITIVES = {
    "float64": idl.float64,
    "float32": idl.float32,
    "int32": idl.int32,
    "uint32": idl.uint32,
    "uint64": idl.uint64,
    "uint8": idl.uint8,
    "int8": idl.int8,
    "byte": idl.byte,
    "string": str,
    "bool": bool,
}
NAME, BASE, ARRAY, SEQUENCE = 2, 1, 3, 4
_CLASSES = {}

#: ROS 2's QoS profiles (rmw_qos_profile_default, rmw_qos_profile_sensor_data).
DEFAULT = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
    Policy.DataRepresentation(use_cdrv0_representation=True),
)
SENSOR_DATA = Qos(
    Policy.Reliability.BestEffort,
    Policy.Durability.Volatile,
    Policy.History.KeepLast(5),
    Policy.DataRepresentation(use_cdrv0_representation=True),
)
#: A reader that keeps everything that arrives (the recorder's).
RECORDING = Qos(
    Policy.Reliability.Reliable(duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(1000),
    Policy.DataRepresentation(use_cdrv0_representation=True),
)
#: Cyclone on the loopback only (the nodes get it from ROS_LOCALHOST_ONLY=1).
LOOPBACK = (
    '<CycloneDDS><Domain Id="any"><General><Interfaces>'
    '<NetworkInterface address="127.0.0.1" multicast="true"/>'
    "</Interfaces></General></Domain></CycloneDDS>"
)


def ros2_type(name):
    """The Cyclone DDS type of ROS 2 type ``name`` (``pkg/msg/Name``), from its definition."""
    if name in _CLASSES:
        return _CLASSES[name]
    annotations, defaults = {}, {}
    for member, (kind, detail) in STORE.fielddefs[name][1]:
        kind = int(kind)
        if kind == NAME:
            annotations[member] = ros2_type(detail)
            defaults[member] = field(default_factory=annotations[member])
        elif kind == BASE:
            annotations[member] = PRIMITIVES[detail[0]]
            defaults[member] = (
                "" if detail[0] == "string" else (False if detail[0] == "bool" else 0)
            )
        elif kind == ARRAY:
            (_, (base, _)), size = detail
            annotations[member] = idl.array[PRIMITIVES[base], size]
            defaults[member] = field(default_factory=lambda size=size: [0.0] * size)
        elif kind == SEQUENCE:
            (element_kind, element), _ = detail
            inner = ros2_type(element) if int(element_kind) == NAME else PRIMITIVES[element[0]]
            annotations[member] = idl.sequence[inner]
            defaults[member] = field(default_factory=list)
    if not annotations:  # rosidl's placeholder member of an empty message
        annotations["structure_needs_at_least_one_member"] = idl.uint8
        defaults["structure_needs_at_least_one_member"] = 0
    package, _, short = name.split("/")

    def body(namespace):
        namespace["__annotations__"] = annotations
        namespace.update(defaults)

    made = types.new_class(
        short, (IdlStruct,), {"typename": f"{package}::msg::dds_::{short}_"}, body
    )
    _CLASSES[name] = dataclasses.dataclass(made)
    return _CLASSES[name]


def stamp():
    ns = time.time_ns()
    return ros2_type("builtin_interfaces/msg/Time")(sec=ns // 10**9, nanosec=ns % 10**9)


def seconds(time_message):
    """A ``builtin_interfaces/Time`` in seconds."""
    return time_message.sec + 1e-9 * time_message.nanosec


class Dds:
    """One participant on ``domain`` (loopback only) with readers and writers by ROS name.

    Samples are taken on one thread that waits on a wait set (no callbacks from Cyclone's
    threads into Python); :meth:`close` stops it and deletes the participant.
    """

    def __init__(self, domain):
        self.domain = Domain(domain, LOOPBACK)
        self.participant = DomainParticipant(domain)
        self.topics, self.entities, self.readers = {}, [], []
        self.waitset = WaitSet(self.participant)
        self.wake = GuardCondition(self.participant)
        self.waitset.attach(self.wake)
        self.lock = threading.Lock()
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._dispatch, daemon=True)
        self.thread.start()

    def topic(self, name, type_name):
        if name not in self.topics:
            self.topics[name] = Topic(self.participant, "rt" + name, ros2_type(type_name))
        return self.topics[name]

    def writer(self, name, type_name, qos=DEFAULT):
        writer = DataWriter(self.participant, self.topic(name, type_name), qos=qos)
        self.entities.append(writer)
        return writer

    def reader(self, name, type_name, callback, qos=RECORDING):
        reader = DataReader(self.participant, self.topic(name, type_name), qos=qos)
        condition = ReadCondition(reader, SampleState.Any | ViewState.Any | InstanceState.Any)
        with self.lock:
            self.readers.append((reader, ros2_type(type_name), callback))
            self.entities += [reader, condition]
            self.waitset.attach(condition)
        self.wake.set(True)
        return reader

    def _dispatch(self):
        while not self.stopped.is_set():
            self.waitset.wait(duration(milliseconds=100))
            self.wake.set(False)
            with self.lock:
                readers = list(self.readers)
            for reader, kind, callback in readers:
                for sample in reader.take(N=256):
                    if isinstance(sample, kind):
                        callback(sample)

    def close(self):
        self.stopped.set()
        self.wake.set(True)
        self.thread.join(timeout=5)
        with self.lock:
            self.readers.clear()
        for entity in reversed(self.entities):
            del entity
        self.entities.clear()


class Recorder:
    """The nodes' topics as they arrive: ``(arrival, message)`` lists."""

    def __init__(
        self,
        dds,
        force_type="geometry_msgs/msg/WrenchStamped",
        force_topic="/phantom/force_feedback",
        cmd_type="geometry_msgs/msg/Twist",
        cmd_topic="/uav/cmd_vel",
    ):
        self.state, self.force, self.cmd, self.diagnostics = [], [], [], []

        def keep(into):
            return lambda message: into.append((time.monotonic(), message))

        dds.reader("/safeteleop/state", "std_msgs/msg/Float64MultiArray", keep(self.state))
        dds.reader(force_topic, force_type, keep(self.force))
        dds.reader(cmd_topic, cmd_type, keep(self.cmd))
        dds.reader("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", keep(self.diagnostics))

    def states(self):
        return np.array([m.data for _, m in list(self.state)])


class Loop(threading.Thread):
    """Call ``step()`` every ``period`` s on a thread until ``stop()``."""

    def __init__(self, period):
        super().__init__(daemon=True)
        self.period = period
        self.stopped = threading.Event()

    def run(self):
        deadline = time.monotonic()
        while not self.stopped.is_set():
            self.step()
            deadline += self.period
            self.stopped.wait(max(0.0, deadline - time.monotonic()))

    def stop(self):
        self.stopped.set()
        self.join(timeout=5)


class Push:
    """A stylus pushed ``depth_m`` away from the person (OpenHaptics −z) over ``ramp_s``
    seconds from ``begin()``: a stand-in device's pose, at the home until then."""

    def __init__(self, depth_m=0.05, ramp_s=2.0):
        self.depth_m, self.ramp_s, self.started = depth_m, ramp_s, float("inf")

    def begin(self):
        """Start the push now."""
        self.started = time.monotonic()

    def __call__(self, t):
        pressed = float(np.clip((time.monotonic() - self.started) / self.ramp_s, 0.0, 1.0))
        return (0.0, 0.0, -self.depth_m * pressed)


class VelocityLoop(Loop):
    """A velocity-controlled airframe: a setpoint ``command = (arrival, v)`` is tracked
    within one control ``dt`` (a stale one, older than 0.5 s, means hover)."""

    def track(self):
        """Take the acceleration that reaches the newest fresh setpoint in ``dt``."""
        arrival, v_cmd = self.command
        fresh = arrival is not None and time.monotonic() - arrival < 0.5
        self.u = ((v_cmd if fresh else np.zeros(3)) - self.v) / self.dt

    def integrate(self):
        """Fly one ``period`` under the held acceleration (exact for a double integrator)."""
        h = self.period
        self.p = self.p + self.v * h + 0.5 * self.u * h * h
        self.v = self.v + self.u * h
        self.ticks += 1


class StandInDevice(Loop):
    """A Touch driver's ROS 2 side: the stylus pose (``displacement(t)``, m, device frame)
    on ``/phantom/pose`` at ``rate_hz``; the force it is sent is kept in ``felt``."""

    def __init__(
        self,
        dds,
        displacement,
        rate_hz=500.0,
        pose_topic="/phantom/pose",
        force_topic="/phantom/force_feedback",
        force_type="geometry_msgs/msg/WrenchStamped",
    ):
        super().__init__(1.0 / rate_hz)
        self.displacement = displacement
        self.pose = dds.writer(pose_topic, "geometry_msgs/msg/PoseStamped")
        self.felt = []
        dds.reader(force_topic, force_type, lambda m: self.felt.append((time.monotonic(), m)))
        self.started = time.monotonic()
        self.last_sent = self.last_stamp = None  # monotonic here; the pose's own stamp

    def step(self):
        x, y, z = self.displacement(time.monotonic() - self.started)
        PoseStamped = ros2_type("geometry_msgs/msg/PoseStamped")
        message = PoseStamped()
        message.header.stamp = stamp()
        message.header.frame_id = "device"
        message.pose.position.x, message.pose.position.y, message.pose.position.z = x, y, z
        message.pose.orientation.w = 1.0
        self.pose.write(message)
        self.last_sent = time.monotonic()
        self.last_stamp = seconds(message.header.stamp)


class StandInUav(VelocityLoop):
    """A velocity-controlled UAV: it holds u = (v_cmd − v)/dt for each ``dt`` and
    integrates exactly at ``rate_hz``; its state on ``/uav/odom`` (twist in the world
    frame: child frame = header frame), or MAVROS's pose and velocity_local topics with
    the sensor-data QoS as MAVROS 2 publishes them."""

    def __init__(
        self, dds, dt=0.05, rate_hz=200.0, mavros=False, start=(0.0, 0.0, 0.0), on_arrival=False
    ):
        super().__init__(1.0 / rate_hz)
        self.dt, self.mavros, self.on_arrival = dt, mavros, on_arrival
        self.lock = threading.Lock()
        self.p, self.v = np.array(start, dtype=float), np.zeros(3)
        self.u = np.zeros(3)
        self.command = (None, np.zeros(3))
        self.ticks, self.per_control = 0, round(dt * rate_hz)
        if mavros:
            self.pose = dds.writer(
                "/mavros/local_position/pose", "geometry_msgs/msg/PoseStamped", SENSOR_DATA
            )
            self.velocity = dds.writer(
                "/mavros/local_position/velocity_local",
                "geometry_msgs/msg/TwistStamped",
                SENSOR_DATA,
            )
            dds.reader(
                "/mavros/setpoint_velocity/cmd_vel",
                "geometry_msgs/msg/TwistStamped",
                lambda m: self.take(m.twist.linear),
                SENSOR_DATA,
            )
        else:
            self.odom = dds.writer("/uav/odom", "nav_msgs/msg/Odometry")
            dds.reader(
                "/uav/cmd_vel",
                "geometry_msgs/msg/Twist",
                lambda m: self.take(m.linear),
                SENSOR_DATA,
            )

    def take(self, linear):
        """A setpoint: kept for the next control tick, or (``on_arrival``) tracked from now:
        the velocity reached one ``dt`` after it came, as the sampled plant of the theory."""
        self.command = (time.monotonic(), np.array([linear.x, linear.y, linear.z]))
        if self.on_arrival:
            with self.lock:
                self.u = (self.command[1] - self.v) / self.dt
                self.held_until = self.command[0] + self.dt

    def step(self):
        with self.lock:
            if self.on_arrival:
                if time.monotonic() > getattr(self, "held_until", 0.0):
                    self.u = -self.v / self.period  # no setpoint for a period: stop
            elif self.ticks % self.per_control == 0:
                self.track()
            self.integrate()
        if self.mavros:
            pose = ros2_type("geometry_msgs/msg/PoseStamped")()
            pose.header.stamp, pose.header.frame_id = stamp(), "map"
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = self.p
            pose.pose.orientation.w = 1.0
            self.pose.write(pose)
            twist = ros2_type("geometry_msgs/msg/TwistStamped")()
            twist.header.stamp, twist.header.frame_id = stamp(), "map"
            twist.twist.linear.x, twist.twist.linear.y, twist.twist.linear.z = self.v
            self.velocity.write(twist)
        else:
            odom = ros2_type("nav_msgs/msg/Odometry")()
            odom.header.stamp, odom.header.frame_id = stamp(), "world"
            odom.child_frame_id = "world"
            odom.pose.pose.orientation.w = 1.0
            odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = self.p
            odom.twist.twist.linear.x, odom.twist.twist.linear.y, odom.twist.twist.linear.z = self.v
            self.odom.write(odom)
