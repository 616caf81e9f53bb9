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
- ``px4`` (ROS 2): PX4 through its own uXRCE-DDS bridge, no MAVROS:
  ``px4_msgs/TrajectorySetpoint`` on ``/fmu/in/trajectory_setpoint`` (NED velocity, the
  position, acceleration, jerk and yaw NaN: not controlled; ``yawspeed`` 0), streamed at
  50 Hz with an ``OffboardControlMode`` heartbeat (velocity only) on
  ``/fmu/in/offboard_control_mode``; the state from ``px4_msgs/VehicleOdometry`` on
  ``/fmu/out/vehicle_odometry`` (:func:`px4_state`), which PX4 publishes best effort and
  transient local (the generator's readers are best effort). While the state is stale,
  no setpoint and no heartbeat: PX4's offboard-loss failsafe acts. Timestamps in µs.
- ``ardupilot`` (ROS 2): ArduPilot's AP_DDS: ``geometry_msgs/TwistStamped`` on
  ``/ap/cmd_vel`` in ``map`` (ENU; AP_DDS ignores other frames than ``map`` and
  ``base_link``), streamed at 50 Hz; the state from ``/ap/pose/filtered`` and
  ``/ap/twist/filtered`` (ENU, best effort). While the state is stale the setpoint is
  zero (GUIDED flies a velocity setpoint until its timeout otherwise).
- ``crazyflie`` (ROS 2): crazyswarm2: ``crazyflie_interfaces/VelocityWorld`` on
  ``/{name}/cmd_velocity_world`` (world frame, z up; ``yaw_rate`` 0), streamed at 50 Hz,
  the state from ``/{name}/pose`` alone (its velocity: :class:`PoseRate`); ``{name}`` is
  the robot (``cf1``; the nodes' ``uav_name`` parameter). A stale state: zero velocity.

Frames: the scenario's obstacles live in the scenario frame. :class:`ScenarioFrame` places
it in the UAV's world frame (ENU for MAVROS): its origin and its yaw (a rotation about
the vertical), private parameters ``_frame_origin:=x,y,z`` and ``_frame_yaw_deg``.
Odometry twist is read in the frame its ``child_frame_id`` names (REP 105: the body), and
rotated into the world by the pose's orientation.
"""

from __future__ import annotations

import math
import re
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

TWIST = "geometry_msgs/Twist"
TWIST_STAMPED = "geometry_msgs/TwistStamped"
PX4_SETPOINT = "px4_msgs/TrajectorySetpoint"
VELOCITY_WORLD = "crazyflie_interfaces/VelocityWorld"
COMMAND_TYPES = (TWIST, TWIST_STAMPED, PX4_SETPOINT, VELOCITY_WORLD)
ODOMETRY = "nav_msgs/Odometry"
PX4_ODOMETRY = "px4_msgs/VehicleOdometry"
OFFBOARD_MODE = "px4_msgs/OffboardControlMode"

#: ENU ↔ NED (PX4's local frame: x north, y east, z down); its own inverse.
ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: PX4's "not controlled" for a setpoint field.
NAN3 = (math.nan, math.nan, math.nan)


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
        ``geometry_msgs/Twist``, ``geometry_msgs/TwistStamped``,
        ``px4_msgs/TrajectorySetpoint`` (NED, velocity only, the other fields NaN) or
        ``crazyflie_interfaces/VelocityWorld``.
    command_frame : str
        ``"world"`` (the UAV's world frame) or ``"yaw"`` (the world rotated by the
        vehicle's heading, as hector_quadrotor reads ``cmd_vel``).
    odom_topic : str or None
        Odometry with the state, of ``odom_type`` (None: pose and velocity topics).
    pose_topic, velocity_topic : str or None
        ``PoseStamped`` and ``TwistStamped`` (world frame) with the state; with a pose
        topic alone the velocity is the pose's rate of change (:class:`PoseRate`).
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
    odom_type : str
        ``nav_msgs/Odometry`` or PX4's ``px4_msgs/VehicleOdometry`` (NED).
    heartbeat_topic : str or None
        Where PX4's ``OffboardControlMode`` goes (velocity only), with every setpoint.
    robot_name : str or None
        The default of ``{name}`` in the topics (crazyswarm2's robot, ``cf1``); the
        nodes' ``uav_name`` parameter sets it.
    ros1 : bool
        Whether the stack has a ROS 1 interface (PX4's DDS bridge, AP_DDS and crazyswarm2
        are ROS 2 only).
    stale_state_s : float
        A state older than this is stale (the generator's watchdog), s: 0.1 for a stack
        that streams its state at 50 Hz or more; crazyswarm2 logs the pose at 10 Hz by
        default.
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
    odom_type: str = ODOMETRY
    heartbeat_topic: str | None = None
    robot_name: str | None = None
    ros1: bool = True
    stale_state_s: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.stale_state_s) and 0.0 < self.stale_state_s <= 5.0):
            raise ValueError(f"stale_state_s must be in (0, 5] s, got {self.stale_state_s!r}")
        if not (math.isfinite(self.max_speed_m_s) and 0 < self.max_speed_m_s <= 1000):
            raise ValueError(f"max_speed_m_s must be in (0, 1000] m/s, got {self.max_speed_m_s!r}")
        if self.command_type not in COMMAND_TYPES:
            raise ValueError(
                f"command_type must be one of {', '.join(COMMAND_TYPES)}, got {self.command_type!r}"
            )
        if self.odom_type not in (ODOMETRY, PX4_ODOMETRY):
            raise ValueError(
                f"odom_type must be {ODOMETRY} or {PX4_ODOMETRY}, got {self.odom_type!r}"
            )
        if self.command_frame not in ("world", "yaw"):
            raise ValueError(f"command_frame must be 'world' or 'yaw', got {self.command_frame!r}")
        if self.state_profile not in STATE_PROFILES:
            raise ValueError(
                f"state_profile must be one of {', '.join(STATE_PROFILES)}, "
                f"got {self.state_profile!r}"
            )
        if (self.odom_topic is None) == (self.pose_topic is None):
            raise ValueError(
                "a UAV preset reads its state from odom_topic, or from pose_topic "
                "(and velocity_topic, or the pose's rate of change)"
            )

    def named(self, name: str | None) -> UavPreset:
        """Return the preset with ``{name}`` in its topics replaced by ``name``.

        Raises
        ------
        ValueError
            If ``name`` is not a ROS name (a letter, then letters, digits, ``_``).
        """
        name = self.robot_name if name is None else name
        if name is None:
            return self
        if not _ROS_NAME.fullmatch(name):
            raise ValueError(f"uav_name must be a ROS name like 'cf1', got {name!r}")
        topics = (
            "command_topic",
            "odom_topic",
            "pose_topic",
            "velocity_topic",
            "heartbeat_topic",
            "body_odom_topic",
        )
        return replace(
            self,
            robot_name=name,
            **{
                field: getattr(self, field).replace("{name}", name)
                for field in topics
                if getattr(self, field) is not None
            },
        )

    def command_message(self, transport: Any, velocity: FloatArray) -> Any:
        """Return the setpoint message for ``velocity`` (m/s, already in the command frame).

        Parameters
        ----------
        transport : Transport
            Makes the message and its stamp (:class:`~safeteleop.apps.ros.transport.Transport`).
        velocity : numpy.ndarray
            The setpoint in the UAV's world frame (ENU, or the yaw frame), shape ``(3,)``.

        Returns
        -------
        object
            A message of ``command_type``: for PX4 the velocity in NED, every other field
            NaN (not controlled) but ``yawspeed`` 0 (hold the heading).
        """
        message = transport.message(self.command_type)
        v = [float(x) for x in velocity]
        if self.command_type == PX4_SETPOINT:
            message.velocity = [float(x) for x in ENU_NED @ np.asarray(v)]
            message.position = message.acceleration = message.jerk = list(NAN3)
            message.yaw, message.yawspeed = math.nan, 0.0
            self.restamp(message, transport)
            return message
        if self.command_type == TWIST:
            linear = message.linear
        else:
            message.header.frame_id = self.world_frame
            self.restamp(message, transport)
            linear = message.vel if self.command_type == VELOCITY_WORLD else message.twist.linear
        linear.x, linear.y, linear.z = v
        return message

    def restamp(self, message: Any, transport: Any) -> None:
        """Give a setpoint message the time now (a streamed one is sent again and again)."""
        if self.command_type == PX4_SETPOINT:
            message.timestamp = microseconds()
        elif self.command_type != TWIST:
            message.header.stamp = transport.stamp()

    def heartbeat(self, transport: Any) -> Any:
        """Return PX4's ``OffboardControlMode`` for velocity setpoints (the others off)."""
        message = transport.message(OFFBOARD_MODE)
        message.timestamp = microseconds()
        message.velocity = True
        return message

    def read_command(self, message: Any) -> FloatArray:
        """Return the velocity of a setpoint message of this preset (ENU, its frame)."""
        if self.command_type == PX4_SETPOINT:
            return np.asarray(ENU_NED @ np.asarray(message.velocity, dtype=float))
        if self.command_type == TWIST:
            linear = message.linear
        else:
            linear = message.vel if self.command_type == VELOCITY_WORLD else message.twist.linear
        return np.array([linear.x, linear.y, linear.z])


def microseconds() -> int:
    """Return the wall-clock time in µs (PX4's ``timestamp`` unit)."""
    return time.time_ns() // 1000


#: How a stack publishes its state, as ROS 2 QoS profiles of the bridge: ROS 2's default,
#: the sensor-data profile (MAVROS 2, AP_DDS) and PX4's ``/fmu/out`` (best effort,
#: transient local).
STATE_PROFILES = ("stream", "sensor_data", "px4_out")
_ROS_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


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
    "px4": UavPreset(
        "px4",
        "/fmu/in/trajectory_setpoint",
        PX4_SETPOINT,
        odom_topic="/fmu/out/vehicle_odometry",
        odom_type=PX4_ODOMETRY,
        heartbeat_topic="/fmu/in/offboard_control_mode",
        setpoint_rate_hz=50.0,
        refuse_stale=True,  # no setpoint, no heartbeat: PX4's offboard-loss failsafe acts
        world_frame="map",
        state_profile="px4_out",
        max_speed_m_s=12.0,  # MPC_XY_VEL_MAX's default
        ros1=False,
    ),
    "ardupilot": UavPreset(
        "ardupilot",
        "/ap/cmd_vel",
        TWIST_STAMPED,
        pose_topic="/ap/pose/filtered",
        velocity_topic="/ap/twist/filtered",
        setpoint_rate_hz=50.0,
        world_frame="map",  # AP_DDS takes map (ENU) or base_link only
        state_profile="sensor_data",
        max_speed_m_s=20.0,  # Copter's WPNAV_SPEED ceiling (2000 cm/s)
        ros1=False,
    ),
    "crazyflie": UavPreset(
        "crazyflie",
        "/{name}/cmd_velocity_world",
        VELOCITY_WORLD,
        pose_topic="/{name}/pose",
        setpoint_rate_hz=50.0,
        world_frame="world",
        state_profile="sensor_data",
        max_speed_m_s=3.0,  # a Crazyflie 2.1 flies ~1 m/s; 3 m/s is already implausible
        robot_name="cf1",
        ros1=False,
        stale_state_s=0.35,  # crazyswarm2's default pose log: 10 Hz (and a radio's jitter)
    ),
}


def _rotation(quaternion: Sequence[float]) -> Rotation:
    from scipy.spatial.transform import Rotation  # SciPy: loaded by the nodes, not the parser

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
    from scipy.spatial.transform import Rotation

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


def px4_state(message: Any) -> tuple[FloatArray, FloatArray, float]:
    """Return the position and velocity (ENU, (3,)) and heading (rad) of a VehicleOdometry.

    ``position`` is in ``pose_frame`` (1 NED, 2 FRD: a local frame with x along the
    vehicle's first heading; both turned to z up the same way), ``q`` (w, x, y, z) turns
    the body FRD frame into it, and ``velocity`` is in ``velocity_frame`` (1 NED, 2 FRD,
    3 body FRD: turned by ``q``). The heading is measured from the ENU frame's x (east)
    towards y. A frame PX4 does not define, or a body velocity without a valid ``q`` (PX4
    sends NaN for an unknown attitude), gives NaN: the watchdog names the state fault.
    """
    nan = np.full(3, np.nan)
    position = (
        ENU_NED @ np.asarray(message.position, dtype=float) if message.pose_frame in (1, 2) else nan
    )
    w, x, y, z = (float(c) for c in message.q)
    try:
        attitude = _rotation((x, y, z, w))  # body FRD → the pose frame
        forward = ENU_NED @ attitude.apply(np.array([1.0, 0.0, 0.0]))
        heading = math.atan2(forward[1], forward[0])
    except ValueError:
        attitude, heading = None, 0.0
    v = np.asarray(message.velocity, dtype=float)
    if message.velocity_frame in (1, 2):
        velocity = ENU_NED @ v
    elif message.velocity_frame == 3 and attitude is not None:
        velocity = ENU_NED @ attitude.apply(v)
    else:
        velocity = nan
    return position, velocity, heading


def px4_attitude(heading: float) -> list[float]:
    """Return PX4's ``q`` (w, x, y, z; body FRD → NED) of a level vehicle heading ``heading``.

    ``heading`` is in the ENU frame (rad from east towards north); PX4's yaw is from north
    towards east, ``π/2 − heading``.
    """
    yaw = math.pi / 2 - heading
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def stamp_seconds(stamp: Any) -> float:
    """Return a ROS time in seconds (ROS 2's ``sec``/``nanosec``, ROS 1's ``secs``/``nsecs``)."""
    if hasattr(stamp, "nanosec"):
        return float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    return float(stamp.secs) + 1e-9 * float(stamp.nsecs)


class PoseRate:
    """The velocity of a UAV that publishes only its pose (crazyswarm2): the pose's rate.

    The difference between the newest pose and the newest one at least ``span_s`` older,
    over their own stamps, smoothed by a first-order filter of time constant ``tau_s``.
    The span keeps two poses stamped close together (a publisher that caught up after a
    stall) from giving a huge rate. A gap longer than ``gap_s``, or a stamp that runs
    backwards, starts again: no velocity until ``span_s`` of poses has come, so a stale
    pose is never differentiated across. A pose stamped as the last one is no news.
    """

    def __init__(self, span_s: float = 0.03, tau_s: float = 0.03, gap_s: float = 0.2) -> None:
        self.span_s, self.tau_s, self.gap_s = span_s, tau_s, gap_s
        self._poses: deque[tuple[float, FloatArray]] = deque()
        self.velocity: FloatArray | None = None

    def update(self, t: float, position: FloatArray) -> FloatArray | None:
        """Take the pose at time ``t`` (s); return the velocity (None: not yet known)."""
        poses = self._poses
        if poses and t == poses[-1][0]:  # the same stamp again (a coarse clock): no news
            return self.velocity
        if poses and not 0.0 < t - poses[-1][0] <= self.gap_s:
            poses.clear()
            self.velocity = None
        poses.append((t, np.asarray(position, dtype=float)))
        while len(poses) > 2 and t - poses[1][0] >= self.span_s:
            poses.popleft()
        (t0, p0), (_, p) = poses[0], poses[-1]
        if t - t0 < self.span_s:
            return self.velocity
        rate = (p - p0) / (t - t0)
        if self.velocity is None:
            self.velocity = rate
        else:
            step = t - poses[-2][0]  # since the last pose: the filter's own time step
            self.velocity = self.velocity + (step / (self.tau_s + step)) * (rate - self.velocity)
        return self.velocity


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
