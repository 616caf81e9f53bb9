"""The ROS 2 message types of the bridge, as Cyclone DDS types with ROS 2's names and layout.

ROS 2 talks DDS on the wire: a ROS 2 type ``pkg/msg/Name`` is the DDS type
``pkg::msg::dds_::Name_`` with the fields of its ``.msg`` definition, in order, in CDR
(XCDR1); a topic ``/phantom/pose`` is the DDS topic ``rt/phantom/pose``. This module
writes, once, the types the bridge needs — from ``builtin_interfaces/msg/Time`` up to
``nav_msgs/msg/Odometry``, the diagnostics, ``/tf`` and the Touch drivers' own
(``omni_msgs``, ``geomagic_control``, whose ROS 2 ports keep the ROS 1 fields) — as
``cyclonedds`` ``IdlStruct`` classes (the maintained Python bindings of Cyclone DDS, the
RMW of many ROS 2 systems), so that no ROS 2 needs to be built here.
``tests/test_ros2_messages.py`` checks every name, field and type against the ROS 2 Humble and
Jazzy definitions as ``rosbags`` ships them (the drivers' types: against their ``.msg`` files in
``driver_msgs/``, parsed by ``rosbags``), and the bytes both ways through ``rosbags``' own
CDR codec.

ROS 2's ``std_msgs/msg/Empty`` has no field; its DDS type carries the placeholder
``structure_needs_at_least_one_member`` (``uint8``) that ``rosidl`` adds, as here.
"""

# No "from __future__ import annotations": cyclonedds reads the field types at run time.
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, byte, float64, int32, sequence, uint8, uint32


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


@dataclass
class Time(IdlStruct, typename=dds_type_name("builtin_interfaces/msg/Time")):
    """``builtin_interfaces/msg/Time``."""

    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename=dds_type_name("std_msgs/msg/Header")):
    """``std_msgs/msg/Header`` (ROS 2: no ``seq``)."""

    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Empty(IdlStruct, typename=dds_type_name("std_msgs/msg/Empty")):
    """``std_msgs/msg/Empty``, with the placeholder member ``rosidl`` gives it in DDS."""

    structure_needs_at_least_one_member: uint8 = 0


@dataclass
class Vector3(IdlStruct, typename=dds_type_name("geometry_msgs/msg/Vector3")):
    """``geometry_msgs/msg/Vector3``."""

    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point(IdlStruct, typename=dds_type_name("geometry_msgs/msg/Point")):
    """``geometry_msgs/msg/Point``."""

    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename=dds_type_name("geometry_msgs/msg/Quaternion")):
    """``geometry_msgs/msg/Quaternion`` (default: the identity)."""

    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename=dds_type_name("geometry_msgs/msg/Pose")):
    """``geometry_msgs/msg/Pose``."""

    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename=dds_type_name("geometry_msgs/msg/PoseStamped")):
    """``geometry_msgs/msg/PoseStamped``."""

    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class Twist(IdlStruct, typename=dds_type_name("geometry_msgs/msg/Twist")):
    """``geometry_msgs/msg/Twist``."""

    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename=dds_type_name("geometry_msgs/msg/TwistStamped")):
    """``geometry_msgs/msg/TwistStamped``."""

    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class Wrench(IdlStruct, typename=dds_type_name("geometry_msgs/msg/Wrench")):
    """``geometry_msgs/msg/Wrench``."""

    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass
class WrenchStamped(IdlStruct, typename=dds_type_name("geometry_msgs/msg/WrenchStamped")):
    """``geometry_msgs/msg/WrenchStamped``."""

    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


def _covariance() -> list[float]:
    return [0.0] * 36


@dataclass
class PoseWithCovariance(IdlStruct, typename=dds_type_name("geometry_msgs/msg/PoseWithCovariance")):
    """``geometry_msgs/msg/PoseWithCovariance`` (row-major 6×6 covariance)."""

    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(  # type: ignore[type-arg,assignment,valid-type]
        default_factory=_covariance
    )


@dataclass
class TwistWithCovariance(
    IdlStruct, typename=dds_type_name("geometry_msgs/msg/TwistWithCovariance")
):
    """``geometry_msgs/msg/TwistWithCovariance`` (row-major 6×6 covariance)."""

    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(  # type: ignore[type-arg,assignment,valid-type]
        default_factory=_covariance
    )


@dataclass
class Odometry(IdlStruct, typename=dds_type_name("nav_msgs/msg/Odometry")):
    """``nav_msgs/msg/Odometry`` (its twist is in ``child_frame_id``, REP 105)."""

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class Transform(IdlStruct, typename=dds_type_name("geometry_msgs/msg/Transform")):
    """``geometry_msgs/msg/Transform``."""

    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename=dds_type_name("geometry_msgs/msg/TransformStamped")):
    """``geometry_msgs/msg/TransformStamped``."""

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename=dds_type_name("tf2_msgs/msg/TFMessage")):
    """``tf2_msgs/msg/TFMessage`` (the ``/tf`` topic)."""

    transforms: sequence[TransformStamped] = field(  # type: ignore[type-arg,assignment]
        default_factory=list
    )


@dataclass
class MultiArrayDimension(IdlStruct, typename=dds_type_name("std_msgs/msg/MultiArrayDimension")):
    """``std_msgs/msg/MultiArrayDimension``."""

    label: str = ""
    size: uint32 = 0
    stride: uint32 = 0


@dataclass
class MultiArrayLayout(IdlStruct, typename=dds_type_name("std_msgs/msg/MultiArrayLayout")):
    """``std_msgs/msg/MultiArrayLayout``."""

    dim: sequence[MultiArrayDimension] = field(  # type: ignore[type-arg,assignment]
        default_factory=list
    )
    data_offset: uint32 = 0


@dataclass
class Float64MultiArray(IdlStruct, typename=dds_type_name("std_msgs/msg/Float64MultiArray")):
    """``std_msgs/msg/Float64MultiArray`` (``/safeteleop/state``)."""

    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: sequence[float64] = field(default_factory=list)  # type: ignore[type-arg,assignment]


@dataclass
class KeyValue(IdlStruct, typename=dds_type_name("diagnostic_msgs/msg/KeyValue")):
    """``diagnostic_msgs/msg/KeyValue``."""

    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename=dds_type_name("diagnostic_msgs/msg/DiagnosticStatus")):
    """``diagnostic_msgs/msg/DiagnosticStatus`` (``level``: OK 0, WARN 1, ERROR 2, STALE 3)."""

    level: byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: sequence[KeyValue] = field(default_factory=list)  # type: ignore[type-arg,assignment]


@dataclass
class DiagnosticArray(IdlStruct, typename=dds_type_name("diagnostic_msgs/msg/DiagnosticArray")):
    """``diagnostic_msgs/msg/DiagnosticArray`` (``/diagnostics``)."""

    header: Header = field(default_factory=Header)
    status: sequence[DiagnosticStatus] = field(  # type: ignore[type-arg,assignment]
        default_factory=list
    )


@dataclass
class OmniFeedback(IdlStruct, typename=dds_type_name("omni_msgs/msg/OmniFeedback")):
    """``omni_msgs/msg/OmniFeedback``: the force to render (N) and the stylus position."""

    force: Vector3 = field(default_factory=Vector3)
    position: Vector3 = field(default_factory=Vector3)


@dataclass
class OmniButtonEvent(IdlStruct, typename=dds_type_name("omni_msgs/msg/OmniButtonEvent")):
    """``omni_msgs/msg/OmniButtonEvent``: 1 while a stylus button is held."""

    grey_button: int32 = 0
    white_button: int32 = 0


@dataclass
class DeviceFeedback(IdlStruct, typename=dds_type_name("geomagic_control/msg/DeviceFeedback")):
    """``geomagic_control/msg/DeviceFeedback``: force, position to hold, per-axis locks."""

    force: Vector3 = field(default_factory=Vector3)
    position: Vector3 = field(default_factory=Vector3)
    lock: sequence[bool] = field(default_factory=list)  # type: ignore[type-arg,assignment]


#: Every type of this module by its ROS 2 name.
TYPES: dict[str, type[IdlStruct]] = {
    "builtin_interfaces/msg/Time": Time,
    "std_msgs/msg/Header": Header,
    "std_msgs/msg/Empty": Empty,
    "geometry_msgs/msg/Vector3": Vector3,
    "geometry_msgs/msg/Point": Point,
    "geometry_msgs/msg/Quaternion": Quaternion,
    "geometry_msgs/msg/Pose": Pose,
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "geometry_msgs/msg/Twist": Twist,
    "geometry_msgs/msg/TwistStamped": TwistStamped,
    "geometry_msgs/msg/Wrench": Wrench,
    "geometry_msgs/msg/WrenchStamped": WrenchStamped,
    "geometry_msgs/msg/PoseWithCovariance": PoseWithCovariance,
    "geometry_msgs/msg/TwistWithCovariance": TwistWithCovariance,
    "nav_msgs/msg/Odometry": Odometry,
    "geometry_msgs/msg/Transform": Transform,
    "geometry_msgs/msg/TransformStamped": TransformStamped,
    "tf2_msgs/msg/TFMessage": TFMessage,
    "std_msgs/msg/MultiArrayDimension": MultiArrayDimension,
    "std_msgs/msg/MultiArrayLayout": MultiArrayLayout,
    "std_msgs/msg/Float64MultiArray": Float64MultiArray,
    "diagnostic_msgs/msg/KeyValue": KeyValue,
    "diagnostic_msgs/msg/DiagnosticStatus": DiagnosticStatus,
    "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray,
    "omni_msgs/msg/OmniFeedback": OmniFeedback,
    "omni_msgs/msg/OmniButtonEvent": OmniButtonEvent,
    "geomagic_control/msg/DeviceFeedback": DeviceFeedback,
}
