"""The stand-ins: the UAV and the operator as nodes, so the whole loop runs on one machine.

:class:`UavNode` is the double integrator with the paper's controller, speaking the UAV
side of a preset (:data:`~safeteleop.apps.ros.uavs.UAVS`); :class:`OperatorNode` is the
simulated operator speaking a haptic device driver's topics (pose out, force in). Both
stand where a real UAV stack and a real device driver stand; ``ros launch`` and
``ros2 launch`` fly the generator between them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from safeteleop.apps.ros.devices import DEVICES, DevicePreset
from safeteleop.apps.ros.output_stage import (
    AxisMap,
)
from safeteleop.apps.ros.transport import Publisher, Topics, Transport
from safeteleop.apps.ros.uavs import (
    ENU_NED,
    IDENTITY_FRAME,
    PX4_ODOMETRY,
    UAVS,
    ScenarioFrame,
    UavPreset,
    microseconds,
    px4_attitude,
    yaw_matrix,
    yaw_quaternion,
)
from safeteleop.config.scenario import Scenario
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import DoubleIntegrator
from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    pass


def _stamped(transport: Transport, type_name: str, frame_id: str, stamp: Any) -> Any:
    """Return a new message of ``type_name`` whose header holds ``stamp`` and ``frame_id``."""
    message = transport.message(type_name)
    message.header.stamp = stamp
    message.header.frame_id = frame_id
    return message


def _place(pose: Any, position: FloatArray, orientation: Sequence[float]) -> None:
    """Set a ``geometry_msgs/Pose``: its position (m) and orientation ``(x, y, z, w)``."""
    pose.position.x, pose.position.y, pose.position.z = position
    q = pose.orientation
    q.x, q.y, q.z, q.w = orientation


class UavNode:
    """The double-integrator UAV with the paper's controller, as a ROS node.

    It plays the UAV side of a preset (:data:`~safeteleop.apps.ros.uavs.UAVS`): the
    generic ``cmd_vel``/``odom`` pair, a MAVROS-like UAV (``TwistStamped`` setpoints in
    ENU; ``local_position/pose``, ``velocity_local`` and ``odom`` with its twist in
    ``base_link``) or a hector-like one (``cmd_vel`` in the yaw frame), so the whole loop
    runs with any preset on one machine.

    Parameters
    ----------
    scenario : Scenario
        Start state, dimension and control period.
    topics : Topics
        Topic names.
    rate_hz : float
        Integration and odometry rate.
    stale_cmd_s : float
        A command older than this counts as zero.
    uav : UavPreset
        Which stack to play.
    frame : ScenarioFrame
        Where the scenario frame sits in this UAV's world frame (its start is placed there).
    heading : float
        The vehicle's heading in its world frame, rad (held: the double integrator does
        not turn); its body frame is rotated by it.
    transport : Transport
        The middleware (ROS 1 or ROS 2).
    """

    def __init__(
        self,
        scenario: Scenario,
        topics: Topics = Topics(),
        rate_hz: float = 200.0,
        stale_cmd_s: float = 0.5,
        uav: UavPreset = UAVS["generic"],
        frame: ScenarioFrame = IDENTITY_FRAME,
        heading: float = 0.0,
        *,
        transport: Transport,
    ) -> None:
        self.transport = transport
        self.m = scenario.dim
        self.dt = scenario.dt
        self.uav = uav
        self.frame = frame
        self.heading = heading
        self.orientation = yaw_quaternion(heading)
        self.plant = DoubleIntegrator(self.m)
        self.plant.reset(scenario.start_position, scenario.start_velocity)
        self.disturbance = scenario.disturbance
        self.period = 1.0 / rate_hz
        self.per_control = max(1, round(self.dt / self.period))
        self.policy = replace(scenario.faults, stale_command_s=stale_cmd_s)
        self.command: tuple[float, FloatArray] | None = None
        self.u_ref = np.zeros(self.m)
        self.ticks = 0
        transport.subscribe(topics.cmd_vel, uav.command_type, self._on_cmd)
        odom_topic = topics.odom or uav.body_odom_topic
        profile = uav.state_profile  # as the stack publishes its state (MAVROS: sensor data)
        self.odom = (
            None if odom_topic is None else transport.publisher(odom_topic, uav.odom_type, profile)
        )
        self.pose: Publisher | None = None
        self.velocity: Publisher | None = None
        if topics.uav_pose is not None:  # a velocity topic too, unless the stack has none
            self.pose = transport.publisher(topics.uav_pose, "geometry_msgs/PoseStamped", profile)
            if topics.velocity is not None:
                self.velocity = transport.publisher(
                    topics.velocity, "geometry_msgs/TwistStamped", profile
                )
        transport.timer(self.period, self._tick)

    def _on_cmd(self, msg: Any) -> None:
        x2d = self.frame.from_command(
            self.uav.read_command(msg), self.m, self.heading, self.uav.command_frame
        )
        self.command = (time.monotonic(), x2d)

    def _tick(self) -> None:
        if self.ticks % self.per_control == 0:
            fresh = self.command is not None and self.policy.command_fresh(
                time.monotonic(), self.command[0]
            )
            x2d = self.command[1] if fresh and self.command else np.zeros(self.m)
            self.u_ref = (x2d - self.plant.velocity) / self.dt
        # The scenario's disturbance, on the node's clock (as the simulation applies it).
        w = self.disturbance(self.ticks * self.period) if self.disturbance is not None else None
        self.plant.step(self.u_ref, self.period, w)
        self.ticks += 1
        stamp = self.transport.stamp()
        world, body = self.uav.world_frame, self.uav.body_frame
        p = self.frame.to_world(self.plant.position)
        v_world = self.frame.rotation[:, : self.m] @ self.plant.velocity
        if self.odom is not None and self.uav.odom_type == PX4_ODOMETRY:
            self.odom.publish(self._px4_odometry(p, v_world))
        elif self.odom is not None:  # REP 105: the twist in the body frame (child_frame_id)
            odom = _stamped(self.transport, "nav_msgs/Odometry", world, stamp)
            odom.child_frame_id = body
            _place(odom.pose.pose, p, self.orientation)
            twist = odom.twist.twist.linear
            twist.x, twist.y, twist.z = yaw_matrix(self.heading).T @ v_world
            self.odom.publish(odom)
        if self.pose is not None:
            pose = _stamped(self.transport, "geometry_msgs/PoseStamped", world, stamp)
            _place(pose.pose, p, self.orientation)
            self.pose.publish(pose)
        if self.velocity is not None:
            velocity = _stamped(self.transport, "geometry_msgs/TwistStamped", world, stamp)
            velocity.twist.linear.x, velocity.twist.linear.y, velocity.twist.linear.z = v_world
            self.velocity.publish(velocity)
        transform = _stamped(self.transport, "geometry_msgs/TransformStamped", world, stamp)
        transform.child_frame_id = body
        translation = transform.transform.translation
        translation.x, translation.y, translation.z = p
        rotation = transform.transform.rotation
        rotation.x, rotation.y, rotation.z, rotation.w = self.orientation
        self.transport.send_transform(transform)

    def _px4_odometry(self, p: FloatArray, v_world: FloatArray) -> Any:
        """Return PX4's ``VehicleOdometry`` of the state (NED, velocity in NED, µs)."""
        odometry = self.transport.message(PX4_ODOMETRY)
        odometry.timestamp = odometry.timestamp_sample = microseconds()
        odometry.pose_frame = odometry.velocity_frame = 1  # NED
        odometry.position = [float(x) for x in ENU_NED @ p]
        odometry.velocity = [float(x) for x in ENU_NED @ v_world]
        odometry.q = px4_attitude(self.heading)
        odometry.quality = 100
        return odometry


class OperatorNode:
    """The simulated operator as a haptic device node (publishes pose, feels force).

    Parameters
    ----------
    scenario : Scenario
        The operator model, plan and device.
    topics : Topics
        Topic names.
    axis_map : AxisMap
        Device ↔ world axes.
    home : sequence of float
        Stylus position (device frame, m) of zero displacement.
    rate_hz : float
        Device loop rate here (the hand is discretised at it).
    device : DevicePreset
        The driver it stands in for: its force type and pose unit.
    transport : Transport
        The middleware (ROS 1 or ROS 2).
    """

    def __init__(
        self,
        scenario: Scenario,
        topics: Topics = Topics(),
        axis_map: AxisMap = AxisMap(),
        home: Sequence[float] = (0.0, 0.0, 0.0),
        rate_hz: float = 200.0,
        device: DevicePreset = DEVICES["generic"],
        *,
        transport: Transport,
    ) -> None:
        self.transport = transport
        self.m = scenario.dim
        profile: DeviceProfile = replace(scenario.device, servo_rate_hz=rate_hz)
        self.operator = SimulatedOperator(scenario.operator, scenario.plan, profile)
        self.W = axis_map.matrix(self.m)
        self.home = np.asarray(home, dtype=float)
        self.felt = np.zeros(self.m)
        self.device_preset = device
        transport.subscribe(topics.force, device.force_type, self._on_force)
        self.pose = transport.publisher(topics.pose, "geometry_msgs/PoseStamped")
        transport.timer(1.0 / rate_hz, self._tick)

    def _on_force(self, msg: Any) -> None:
        self.felt = self.W @ self.device_preset.read_force(msg)

    def _tick(self) -> None:
        d = self.operator.step(self.felt)
        pose = _stamped(
            self.transport, "geometry_msgs/PoseStamped", "device", self.transport.stamp()
        )
        position = (self.home + self.W.T @ d) / self.device_preset.scale
        _place(pose.pose, position, (0.0, 0.0, 0.0, 1.0))
        self.pose.publish(pose)
