"""UAV presets for the ROS bridge: the setpoint and state topics, types and frames of real stacks.

A preset is data: where the UAV takes its velocity setpoint and in which type and frame,
where its state comes from, and whether setpoints must stream at a fixed rate.
``safeteleop ros generator --uav NAME`` (and ``ros uav``, which plays the UAV side of a
preset) use one; the nodes' private parameters override the topics (``_cmd_vel_topic``,
``_odom_topic``, ``_pose_topic_uav``, ``_velocity_topic``) and the rate
(``_setpoint_rate_hz``).

- ``generic``: ``geometry_msgs/Twist`` on ``/uav/cmd_vel`` in the world frame;
  ``nav_msgs/Odometry`` on ``/uav/odom``. A command per control step.
- ``mavros``: MAVROS with PX4 (or ArduPilot): ``geometry_msgs/TwistStamped`` on
  ``/mavros/setpoint_velocity/cmd_vel`` in the local ENU frame (``map``), streamed at
  ``setpoint_rate_hz`` (50 Hz; PX4 needs more than 2 Hz to enter and stay in OFFBOARD);
  the state from ``/mavros/local_position/pose`` (``PoseStamped``, ENU) and
  ``/mavros/local_position/velocity_local`` (``TwistStamped``, ENU). ``local_position/odom``
  is not used by default: its twist is in ``base_link`` (see :func:`odometry_velocity`).
  While the state is stale the generator publishes no setpoint at all, so PX4 leaves
  OFFBOARD by its own failsafe (``COM_OF_LOSS_T``). Arming and switching to OFFBOARD
  stay the pilot's.
- ``hector``: hector_quadrotor: ``geometry_msgs/Twist`` on ``/cmd_vel`` in the vehicle's
  yaw-rotated frame (x forward along the heading, z up), state as ``nav_msgs/Odometry``
  on ``/ground_truth/state``.

Frames: the scenario's obstacles live in the scenario frame. :class:`ScenarioFrame` places
it in the UAV's world frame (ENU for MAVROS): its origin and its yaw (a rotation about
the vertical), private parameters ``_frame_origin:=x,y,z`` and ``_frame_yaw_deg``.
Odometry twist is read in the frame its ``child_frame_id`` names (REP 105: the body), and
rotated into the world by the pose's orientation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from safeteleop.validation import FloatArray

TWIST = "geometry_msgs/Twist"
TWIST_STAMPED = "geometry_msgs/TwistStamped"


@dataclass(frozen=True)
class UavPreset:
    """How one UAV stack takes setpoints and gives its state (see the module docstring).

    Parameters
    ----------
    name : str
        The preset's name.
    command_topic : str
        Where the velocity setpoint goes.
    command_type : str
        ``geometry_msgs/Twist`` or ``geometry_msgs/TwistStamped``.
    command_frame : str
        ``"world"`` (the UAV's world frame) or ``"yaw"`` (the world rotated by the
        vehicle's heading, as hector_quadrotor reads ``cmd_vel``).
    odom_topic : str or None
        ``nav_msgs/Odometry`` with the state (None: pose and velocity topics).
    pose_topic, velocity_topic : str or None
        ``PoseStamped`` and ``TwistStamped`` (world frame) with the state.
    setpoint_rate_hz : float or None
        Stream the latest setpoint at this rate (None: one per control step).
    refuse_stale : bool
        Publish no setpoint while the state is stale (the stack's own failsafe takes
        over) instead of a zero one.
    world_frame, body_frame : str
        The stack's frame names (``map``/``base_link`` for MAVROS).
    body_odom_topic : str or None
        Odometry the stack also publishes with its twist in the body frame (MAVROS's
        ``local_position/odom``), not read by default; ``safeteleop ros uav`` plays it.
    state_profile : str
        How the stack publishes its state: ``"stream"`` (ROS 2's default QoS) or
        ``"sensor_data"`` (ROS 2's sensor-data QoS, best effort, as MAVROS 2 does); the
        generator reads either (its readers are best effort), ``safeteleop ros2 uav``
        publishes so.
    max_speed_m_s : float
        The airframe's largest speed, m/s: a state faster than this is implausible (a
        fault, :class:`~safeteleop.loop.faults.FaultPolicy`'s ``max_speed_m_s``).
    """

    name: str
    command_topic: str
    command_type: str
    command_frame: str = "world"
    odom_topic: str | None = None
    pose_topic: str | None = None
    velocity_topic: str | None = None
    setpoint_rate_hz: float | None = None
    refuse_stale: bool = False
    world_frame: str = "world"
    body_frame: str = "base_link"
    body_odom_topic: str | None = None
    state_profile: str = "stream"
    max_speed_m_s: float = 20.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_speed_m_s) and 0 < self.max_speed_m_s <= 1000):
            raise ValueError(f"max_speed_m_s must be in (0, 1000] m/s, got {self.max_speed_m_s!r}")
        if self.command_type not in (TWIST, TWIST_STAMPED):
            raise ValueError(
                f"command_type must be {TWIST} or {TWIST_STAMPED}, got {self.command_type!r}"
            )
        if self.command_frame not in ("world", "yaw"):
            raise ValueError(f"command_frame must be 'world' or 'yaw', got {self.command_frame!r}")
        if self.state_profile not in ("stream", "sensor_data"):
            raise ValueError(
                f"state_profile must be 'stream' or 'sensor_data', got {self.state_profile!r}"
            )
        if (self.odom_topic is None) == (self.pose_topic is None or self.velocity_topic is None):
            raise ValueError(
                "a UAV preset reads its state from odom_topic, or from both "
                "pose_topic and velocity_topic"
            )

    def command_message(self, transport: Any, velocity: FloatArray) -> Any:
        """Return the setpoint message for ``velocity`` (m/s, already in the command frame).

        Parameters
        ----------
        transport : Transport
            Makes the message and its stamp (:class:`~safeteleop.apps.ros.transport.Transport`).
        velocity : numpy.ndarray
            The setpoint, shape ``(3,)``.

        Returns
        -------
        object
            A ``Twist`` or ``TwistStamped`` of the transport.
        """
        message = transport.message(self.command_type)
        if self.command_type == TWIST_STAMPED:
            message.header.stamp = transport.stamp()
            message.header.frame_id = self.world_frame
            linear = message.twist.linear
        else:
            linear = message.linear
        linear.x, linear.y, linear.z = (float(x) for x in velocity)
        return message

    def read_command(self, message: Any) -> FloatArray:
        """Return the velocity of a setpoint message of this preset (its frame)."""
        linear = message.twist.linear if self.command_type == TWIST_STAMPED else message.linear
        return np.array([linear.x, linear.y, linear.z])


UAVS = {
    "generic": UavPreset(
        "generic", "/uav/cmd_vel", TWIST, odom_topic="/uav/odom", body_frame="uav"
    ),
    "mavros": UavPreset(
        "mavros",
        "/mavros/setpoint_velocity/cmd_vel",
        TWIST_STAMPED,
        pose_topic="/mavros/local_position/pose",
        velocity_topic="/mavros/local_position/velocity_local",
        setpoint_rate_hz=50.0,
        refuse_stale=True,
        world_frame="map",
        body_odom_topic="/mavros/local_position/odom",
        state_profile="sensor_data",
        max_speed_m_s=12.0,  # PX4's MPC_XY_VEL_MAX default
    ),
    "hector": UavPreset(
        "hector", "/cmd_vel", TWIST, command_frame="yaw", odom_topic="/ground_truth/state"
    ),
}


def _rotation(quaternion: Sequence[float]) -> Rotation:
    q = np.asarray(quaternion, dtype=float)
    norm = float(np.linalg.norm(q)) if q.shape == (4,) else math.nan
    if not (math.isfinite(norm) and norm > 1e-9):
        raise ValueError(f"orientation must be a non-zero finite quaternion, got {quaternion!r}")
    return Rotation.from_quat(q / norm)


def rotate(quaternion: Sequence[float], vector: FloatArray) -> FloatArray:
    """Rotate ``vector`` (3,) by the quaternion ``(x, y, z, w)`` (body → world; SciPy's).

    A quaternion that is not of unit length is normalised; a zero or non-finite one
    raises ``ValueError``.
    """
    return np.asarray(_rotation(quaternion).apply(np.asarray(vector, dtype=float)))


def yaw_of(quaternion: Sequence[float]) -> float:
    """Return the heading (rad, about +z, from +x) of the orientation ``(x, y, z, w)``."""
    forward = rotate(quaternion, np.array([1.0, 0.0, 0.0]))
    return math.atan2(forward[1], forward[0])


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Return the orientation ``(x, y, z, w)`` of a level vehicle heading ``yaw`` (rad)."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def yaw_matrix(yaw: float) -> FloatArray:
    """Return the rotation by ``yaw`` (rad) about the vertical, ``(3, 3)``."""
    return np.asarray(Rotation.from_euler("z", yaw).as_matrix())


def odometry_velocity(message: Any) -> FloatArray:
    """Return an ``nav_msgs/Odometry``'s linear velocity in its parent (world) frame.

    The twist is in ``child_frame_id`` (REP 105, MAVROS's ``base_link``); when that names
    a frame other than ``header.frame_id`` it is rotated by the pose's orientation.
    """
    linear = message.twist.twist.linear
    v = np.array([linear.x, linear.y, linear.z])
    child = message.child_frame_id.strip("/")
    if child and child != message.header.frame_id.strip("/"):
        q = message.pose.pose.orientation
        v = rotate((q.x, q.y, q.z, q.w), v)
    return v


@dataclass(frozen=True)
class ScenarioFrame:
    """Where the scenario frame sits in the UAV's world frame (ENU for MAVROS).

    Parameters
    ----------
    origin : sequence of float
        The scenario's origin in world coordinates, m (3 numbers).
    yaw : float
        The rotation of the scenario's axes about the world's vertical, rad (the
        scenario's +x is world ``(cos yaw, sin yaw, 0)``).
    """

    origin: tuple[float, ...] = (0.0, 0.0, 0.0)
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if len(self.origin) != 3 or not all(math.isfinite(float(o)) for o in self.origin):
            raise ValueError(f"frame origin must be 3 finite numbers (m), got {self.origin!r}")
        if not math.isfinite(self.yaw):
            raise ValueError(f"frame yaw must be finite, got {self.yaw!r}")

    @property
    def rotation(self) -> FloatArray:
        """``R`` with ``world = origin + R @ scenario``."""
        return yaw_matrix(self.yaw)

    def to_scenario(
        self,
        position: FloatArray,
        velocity: FloatArray,
        m: int,
    ) -> tuple[FloatArray, FloatArray]:
        """Return world position and velocity (3,) in the scenario frame, first ``m`` axes."""
        R = self.rotation
        p = R.T @ (np.asarray(position, dtype=float) - np.asarray(self.origin))
        v = R.T @ np.asarray(velocity, dtype=float)
        return p[:m], v[:m]

    def to_world(self, position: FloatArray) -> FloatArray:
        """Return a scenario position (m,) in world coordinates (3,)."""
        padded = np.zeros(3)
        padded[: len(position)] = position
        return np.asarray(self.origin) + self.rotation @ padded

    def command(
        self, velocity: FloatArray, heading: float = 0.0, frame: str = "world"
    ) -> FloatArray:
        """Return a scenario velocity (m,) as a setpoint (3,) in ``frame``.

        ``"world"``: the world frame; ``"yaw"``: the world rotated by the vehicle's
        ``heading`` (rad), as hector_quadrotor reads ``cmd_vel``.
        """
        padded = np.zeros(3)
        padded[: len(velocity)] = velocity
        world = self.rotation @ padded
        return yaw_matrix(heading).T @ world if frame == "yaw" else world

    def from_command(
        self, setpoint: FloatArray, m: int, heading: float = 0.0, frame: str = "world"
    ) -> FloatArray:
        """Return a setpoint (3,) in ``frame`` as a scenario velocity (first ``m`` axes)."""
        world = np.asarray(setpoint, dtype=float)
        if frame == "yaw":
            world = yaw_matrix(heading) @ world
        return (self.rotation.T @ world)[:m]


#: The scenario frame at the world's origin, unrotated (the default of every node).
IDENTITY_FRAME = ScenarioFrame()
