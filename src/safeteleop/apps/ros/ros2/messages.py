"""The ROS 2 message types of the bridge, as Cyclone DDS types with ROS 2's names and layout.

ROS 2 talks DDS on the wire: a ROS 2 type ``pkg/msg/Name`` is the DDS type
``pkg::msg::dds_::Name_`` with the fields of its ``.msg`` definition, in order, in CDR
(XCDR1); a topic ``/phantom/pose`` is the DDS topic ``rt/phantom/pose``. This module
writes, once, the types the bridge needs — from ``builtin_interfaces/msg/Time`` up to
``nav_msgs/msg/Odometry``, the diagnostics, ``/tf`` and the Touch drivers' own
(``omni_msgs``, ``geomagic_control``, whose ROS 2 ports keep the ROS 1 fields) — as
``cyclonedds`` ``IdlStruct`` classes (the maintained Python bindings of Cyclone DDS, the
RMW of many ROS 2 systems), so that no ROS 2 needs to be built here.
``tests/apps/test_ros2_messages.py`` checks every name, field and type against the ROS 2 Humble and
Jazzy definitions as ``rosbags`` ships them (the drivers' types: against their ``.msg`` files in
``driver_msgs/``, parsed by ``rosbags``), and the bytes both ways through ``rosbags``' own
CDR codec.

Each type is one call of :func:`message_type`: its ROS 2 name and its fields in order, each
default the ROS 2 one (zero, an empty string or list, a fresh nested message).
ROS 2's ``std_msgs/msg/Empty`` has no field; its DDS type carries the placeholder
``structure_needs_at_least_one_member`` (``uint8``) that ``rosidl`` adds, as here.
"""

# No "from __future__ import annotations": cyclonedds reads the field types at run time.
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import (
    array,
    byte,
    float32,
    float64,
    int8,
    int32,
    sequence,
    uint8,
    uint32,
    uint64,
)

#: Cyclone's fixed-size arrays and sequences, indexed at run time (``Array[float64, 36]``);
#: typed loosely, as their classes do not declare that they are generic.
Array: Any = array
Sequence: Any = sequence


def dds_type_name(ros_type: str) -> str:
    """Return the DDS type name of a ROS 2 type: ``pkg/msg/Name`` → ``pkg::msg::dds_::Name_``.

    Raises
    ------
    ValueError
        If ``ros_type`` is not ``package/msg/Name``.
    """
    parts = ros_type.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise ValueError(f"ros_type must be 'package/msg/Name', got {ros_type!r}")
    package, _, name = parts
    return f"{package}::msg::dds_::{name}_"


def dds_topic_name(topic: str) -> str:
    """Return the DDS topic of a ROS 2 topic: ``/phantom/pose`` → ``rt/phantom/pose``.

    Raises
    ------
    ValueError
        If ``topic`` is not an absolute ROS name.
    """
    if not topic.startswith("/") or topic == "/" or "//" in topic:
        raise ValueError(f"topic must be an absolute ROS name like '/phantom/pose', got {topic!r}")
    return "rt" + topic


#: Every type of this module by its ROS 2 name (each added as it is made).
TYPES: dict[str, Any] = {}


def _default(kind: Any) -> Any:
    """Return the dataclass field of a member of IDL type ``kind``, with ROS 2's default."""
    if isinstance(kind, type) and issubclass(kind, IdlStruct):
        return field(default_factory=kind)
    base, *holders = (
        typing.get_args(kind) if typing.get_origin(kind) is typing.Annotated else (kind,)
    )
    if holders and isinstance(holders[0], array):  # a fixed-size array: zeros
        length, element = holders[0].length, _default(holders[0].subtype).default
        return field(default_factory=lambda: [element] * length)
    if holders and isinstance(holders[0], sequence):
        return field(default_factory=list)
    return field(default={int: 0, float: 0.0, str: "", bool: False}[base])


def message_type(ros_type: str, doc: str = "", **fields: Any) -> Any:
    """Return the Cyclone DDS type of ROS 2 ``ros_type``: ``fields`` in order, ROS 2's defaults.

    Parameters
    ----------
    ros_type : str
        ``package/msg/Name``.
    doc : str
        What the type is for (its docstring after its name).
    **fields : Any
        Each member's IDL type (``float64``, ``str``, a message type, ``Sequence[…]``,
        ``Array[…, n]``), or a ``(type, default)`` pair for another default.

    Returns
    -------
    type
        A dataclass of ``IdlStruct`` named ``pkg::msg::dds_::Name_`` on the wire (also in
        :data:`TYPES`).
    """
    name = ros_type.rsplit("/", 1)[-1]
    namespace: dict[str, Any] = {
        "__annotations__": {},
        "__module__": __name__,
        "__qualname__": name,
        "__doc__": f"``{ros_type}``{doc}.",
    }
    for member, kind in fields.items():
        kind, value = kind if isinstance(kind, tuple) else (kind, None)
        namespace["__annotations__"][member] = kind
        namespace[member] = _default(kind) if value is None else field(default=value)
    made = types.new_class(
        name,
        (IdlStruct,),
        {"typename": dds_type_name(ros_type)},
        lambda body: body.update(namespace),
    )
    TYPES[ros_type] = dataclass(made)
    return TYPES[ros_type]


_XYZ: dict[str, Any] = {"x": float64, "y": float64, "z": float64}
Time = message_type("builtin_interfaces/msg/Time", sec=int32, nanosec=uint32)
Header = message_type("std_msgs/msg/Header", " (ROS 2: no ``seq``)", stamp=Time, frame_id=str)
Empty = message_type(
    "std_msgs/msg/Empty",
    ", with the placeholder member ``rosidl`` gives it in DDS",
    structure_needs_at_least_one_member=uint8,
)
Vector3 = message_type("geometry_msgs/msg/Vector3", **_XYZ)
Point = message_type("geometry_msgs/msg/Point", **_XYZ)
Quaternion = message_type(
    "geometry_msgs/msg/Quaternion", " (default: the identity)", **_XYZ, w=(float64, 1.0)
)
Pose = message_type("geometry_msgs/msg/Pose", position=Point, orientation=Quaternion)
PoseStamped = message_type("geometry_msgs/msg/PoseStamped", header=Header, pose=Pose)
Twist = message_type("geometry_msgs/msg/Twist", linear=Vector3, angular=Vector3)
TwistStamped = message_type("geometry_msgs/msg/TwistStamped", header=Header, twist=Twist)
Wrench = message_type("geometry_msgs/msg/Wrench", force=Vector3, torque=Vector3)
WrenchStamped = message_type("geometry_msgs/msg/WrenchStamped", header=Header, wrench=Wrench)
PoseWithCovariance = message_type(
    "geometry_msgs/msg/PoseWithCovariance",
    " (row-major 6×6 covariance)",
    pose=Pose,
    covariance=Array[float64, 36],
)
TwistWithCovariance = message_type(
    "geometry_msgs/msg/TwistWithCovariance",
    " (row-major 6×6 covariance)",
    twist=Twist,
    covariance=Array[float64, 36],
)
Odometry = message_type(
    "nav_msgs/msg/Odometry",
    " (its twist is in ``child_frame_id``, REP 105)",
    header=Header,
    child_frame_id=str,
    pose=PoseWithCovariance,
    twist=TwistWithCovariance,
)
Transform = message_type("geometry_msgs/msg/Transform", translation=Vector3, rotation=Quaternion)
TransformStamped = message_type(
    "geometry_msgs/msg/TransformStamped", header=Header, child_frame_id=str, transform=Transform
)
TFMessage = message_type(
    "tf2_msgs/msg/TFMessage", " (the ``/tf`` topic)", transforms=Sequence[TransformStamped]
)
MultiArrayDimension = message_type(
    "std_msgs/msg/MultiArrayDimension", label=str, size=uint32, stride=uint32
)
MultiArrayLayout = message_type(
    "std_msgs/msg/MultiArrayLayout", dim=Sequence[MultiArrayDimension], data_offset=uint32
)
Float64MultiArray = message_type(
    "std_msgs/msg/Float64MultiArray",
    " (``/safeteleop/state``)",
    layout=MultiArrayLayout,
    data=Sequence[float64],
)
KeyValue = message_type("diagnostic_msgs/msg/KeyValue", key=str, value=str)
DiagnosticStatus = message_type(
    "diagnostic_msgs/msg/DiagnosticStatus",
    " (``level``: OK 0, WARN 1, ERROR 2, STALE 3)",
    level=byte,
    name=str,
    message=str,
    hardware_id=str,
    values=Sequence[KeyValue],
)
DiagnosticArray = message_type(
    "diagnostic_msgs/msg/DiagnosticArray",
    " (``/diagnostics``)",
    header=Header,
    status=Sequence[DiagnosticStatus],
)
OmniFeedback = message_type(
    "omni_msgs/msg/OmniFeedback",
    ": the force to render (N) and the stylus position",
    force=Vector3,
    position=Vector3,
)
OmniButtonEvent = message_type(
    "omni_msgs/msg/OmniButtonEvent",
    ": 1 while a stylus button is held",
    grey_button=int32,
    white_button=int32,
)
DeviceFeedback = message_type(
    "geomagic_control/msg/DeviceFeedback",
    ": force, position to hold, per-axis locks",
    force=Vector3,
    position=Vector3,
    lock=Sequence[bool],
)

# The autopilots' own types (px4_msgs at MESSAGE_VERSION 0, crazyswarm2's
# crazyflie_interfaces), field by field as their ``.msg`` files give them
# (tests/apps/test_ros2_stacks.py checks each against the stacks' published field lists).
_XYZ32 = Array[float32, 3]
TrajectorySetpoint = message_type(
    "px4_msgs/msg/TrajectorySetpoint",
    ": PX4's offboard setpoint (NED, m, m/s; NaN: not controlled; ``timestamp`` in µs)",
    timestamp=uint64,
    position=_XYZ32,
    velocity=_XYZ32,
    acceleration=_XYZ32,
    jerk=_XYZ32,
    yaw=float32,
    yawspeed=float32,
)
OffboardControlMode = message_type(
    "px4_msgs/msg/OffboardControlMode",
    ": the offboard heartbeat (which setpoint fields PX4 follows; above 2 Hz to stay)",
    timestamp=uint64,
    position=bool,
    velocity=bool,
    acceleration=bool,
    attitude=bool,
    body_rate=bool,
    thrust_and_torque=bool,
    direct_actuator=bool,
)
VehicleOdometry = message_type(
    "px4_msgs/msg/VehicleOdometry",
    ": PX4's state (``pose_frame`` 1 NED, 2 FRD; ``q`` w first; ``velocity_frame`` 1 NED, "
    "2 FRD, 3 body FRD)",
    timestamp=uint64,
    timestamp_sample=uint64,
    pose_frame=uint8,
    position=_XYZ32,
    q=Array[float32, 4],
    velocity_frame=uint8,
    velocity=_XYZ32,
    angular_velocity=_XYZ32,
    position_variance=_XYZ32,
    orientation_variance=_XYZ32,
    velocity_variance=_XYZ32,
    reset_counter=uint8,
    quality=int8,
)
VelocityWorld = message_type(
    "crazyflie_interfaces/msg/VelocityWorld",
    ": crazyswarm2's world-frame velocity setpoint (m/s) and yaw rate",
    header=Header,
    vel=Vector3,
    yaw_rate=float32,
)
