"""The bridge core: the haptic generator node, and every node made from its parameters.

One implementation for ROS 1 (:mod:`safeteleop.apps.ros.ros1.bridge`, rospy) and ROS 2
(:mod:`safeteleop.apps.ros.ros2.bridge`, DDS): :class:`GeneratorNode` asks its
:class:`~safeteleop.apps.ros.transport.Transport` for messages, subscriptions,
publishers, parameters and a clock, and does everything else — the stylus and its
buttons and the force at the servo rate (:mod:`.output_stage`), the
:class:`~safeteleop.loop.station.Station` (the force law, the watchdogs, the device's
output stage), the UAV's state from odometry or a pose and a velocity, the setpoints of a
UAV preset, and the state and diagnostics topics (:mod:`.watchdogs`). :func:`start_node`
makes it, or a stand-in of :mod:`.stand_ins`, with the node's parameters applied. The
topics, types and behaviour are described in :mod:`safeteleop.apps.ros.ros1.bridge`; the
ROS 2 naming and QoS in :mod:`safeteleop.apps.ros.ros2.bridge`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from safeteleop.apps.ros.devices import DEVICES, DevicePreset
from safeteleop.apps.ros.output_stage import (
    AxisMap,
    ServoClock,
    Stylus,
    device_parameters,
    numbers,
    servo_ticks,
    setpoint_ticks,
    xyz,
)
from safeteleop.apps.ros.stand_ins import OperatorNode, UavNode
from safeteleop.apps.ros.transport import ARM_TOPIC, BUTTON_TYPE, Topics, Transport
from safeteleop.apps.ros.uavs import (
    IDENTITY_FRAME,
    OFFBOARD_MODE,
    PX4_ODOMETRY,
    UAVS,
    PoseRate,
    ScenarioFrame,
    UavPreset,
    odometry_velocity,
    px4_state,
    stamp_seconds,
    yaw_of,
)
from safeteleop.apps.ros.watchdogs import Diagnostics, fault_code, refuses_setpoints
from safeteleop.config.laws import Condition
from safeteleop.config.scenario import Scenario
from safeteleop.loop.faults import Fault
from safeteleop.loop.station import Station
from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    pass

#: The node kinds of a bridge.
NODES = ("generator", "uav", "operator")


class GeneratorNode:
    """The haptic generator between the device and the UAV (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Obstacles, dt, K and the device profile.
    condition : Condition
        The force law.
    topics : Topics
        Topic names.
    axis_map : AxisMap
        Device ↔ world axes.
    home : sequence of float, optional
        Stylus position (device frame, m, after the preset's scale) that means zero
        displacement. Default: the first pose received, where the stylus rests when
        the node starts (as a person expects of a Touch resting in its inkwell).
    stale_pose_s, stale_odom_s : float
        Watchdog timeouts, s (``stale_odom_s`` None: the UAV preset's ``stale_state_s``).
    device : DevicePreset
        The driver's force type, pose unit and buttons
        (:data:`~safeteleop.apps.ros.devices.DEVICES`). With buttons, the grey one re-arms
        after a fault (stylus at rest) and the white one is a clutch: while it is held the
        command is zero, and where it is let go becomes the new home.
    servo_rate_hz : float, optional
        Rate of the force stream (default the device profile's servo rate, 1 kHz for
        the Touch): between control steps the device's output stage
        (:class:`~safeteleop.loop.device.ForceOutput`: clamp, rate limit, ramps) runs at
        this rate and every tick is published, as the driver's servo loop expects. A
        control period must be a whole number of ticks.
    uav : UavPreset
        The UAV stack's setpoint type, frame and rate and where its state comes from
        (:data:`~safeteleop.apps.ros.uavs.UAVS`). A preset with ``refuse_stale``
        (MAVROS) gets no setpoint at all while the state is stale or missing.
    frame : ScenarioFrame
        Where the scenario frame sits in the UAV's world frame (origin, yaw).
    transport : Transport
        The middleware (ROS 1 or ROS 2).
    """

    def __init__(
        self,
        scenario: Scenario,
        condition: Condition,
        topics: Topics = Topics(),
        axis_map: AxisMap = AxisMap(),
        home: Sequence[float] | None = None,
        stale_pose_s: float = 0.5,
        stale_odom_s: float | None = None,
        device: DevicePreset = DEVICES["generic"],
        servo_rate_hz: float | None = None,
        uav: UavPreset = UAVS["generic"],
        frame: ScenarioFrame = IDENTITY_FRAME,
        *,
        transport: Transport,
    ) -> None:
        self.transport = transport
        self.scenario = scenario
        self.m = scenario.dim
        self.device = scenario.device
        self.generator = condition.law.create(
            scenario.barriers,
            scenario.dt,
            scenario.K,
            command_limit=self.device.max_command_speed(self.m),
        )
        self.W = axis_map.matrix(self.m)
        self.stylus = Stylus(
            device, home, lambda message: transport.info(f"safeteleop generator: {message}")
        )
        self.stale_pose_s = stale_pose_s
        self.stale_odom_s = stale_odom_s = (
            uav.stale_state_s if stale_odom_s is None else stale_odom_s
        )
        rate = self.device.servo_rate_hz if servo_rate_hz is None else servo_rate_hz
        self.servo_period, self.per_control = servo_ticks(scenario.dt, rate)
        policy = replace(
            scenario.faults,
            stale_input_s=stale_pose_s,
            stale_state_s=stale_odom_s,
            max_speed_m_s=min(scenario.faults.max_speed_m_s, uav.max_speed_m_s),
        )
        # The station of the simulation and the live loop; its output ticks at the servo rate.
        self.station = Station(
            self.generator,
            self.device,
            scenario.barriers,
            self.m,
            policy,
            on_fault=self._on_fault,
            period=self.servo_period,
            plausible=True,  # the state comes over the network: checked before it is used
        )
        self.handler = self.station.handler
        self.output = self.station.output
        self.uav = uav
        self.frame = frame
        self.per_setpoint = setpoint_ticks(uav.setpoint_rate_hz, self.servo_period)
        self.pose: tuple[float, FloatArray] | None = None
        # The UAV's state in its world frame: (arrival, position (3,), velocity (3,),
        # heading); from odometry, or from a pose and a velocity topic (the older arrival).
        self.odom: tuple[float, FloatArray, FloatArray, float] | None = None
        self._uav_pose: tuple[float, FloatArray, float] | None = None
        self._uav_velocity: tuple[float, FloatArray] | None = None
        self.setpoint: Any = None  # the latest setpoint message; None: refused
        self.refusing = False
        self._last_arm: str | None = None  # what the last re-arm said (logged on a change)
        self.device_preset = device
        self.steps = 0
        self._start = time.monotonic()
        if topics.odom is None and topics.uav_pose is None:
            raise ValueError("the UAV state needs an odometry topic, or a pose topic")
        # A UAV that gives only its pose (crazyswarm2): its velocity is the pose's rate.
        self._pose_rate = (
            PoseRate(gap_s=2 * stale_odom_s)
            if topics.odom is None and topics.velocity is None
            else None
        )
        self._pose_clock: str | None = None  # "stamp" or "arrival", chosen by the first pose
        transport.subscribe(ARM_TOPIC, "std_msgs/Empty", self._on_arm, "events")
        transport.subscribe(topics.pose, "geometry_msgs/PoseStamped", self._on_pose)
        if topics.odom is not None:
            transport.subscribe(topics.odom, uav.odom_type, self._on_odom)
        else:
            assert topics.uav_pose is not None
            transport.subscribe(topics.uav_pose, "geometry_msgs/PoseStamped", self._on_uav_pose)
            if topics.velocity is not None:
                transport.subscribe(
                    topics.velocity, "geometry_msgs/TwistStamped", self._on_uav_velocity
                )
        if device.button_topic is not None:
            transport.subscribe(device.button_topic, BUTTON_TYPE, self._on_button, "events")
        self.cmd = transport.publisher(topics.cmd_vel, uav.command_type)
        self.heartbeat = (
            None
            if uav.heartbeat_topic is None
            else transport.publisher(uav.heartbeat_topic, OFFBOARD_MODE)
        )
        self.force = transport.publisher(topics.force, device.force_type)
        self.state = transport.publisher(topics.state, "std_msgs/Float64MultiArray", "record")
        self.diagnostics = Diagnostics(
            transport, "safeteleop generator", "waiting for the stylus pose and the odometry"
        )
        self.servo_clock = ServoClock(self.servo_period)
        self.thread = threading.Thread(target=self._serve, name="safeteleop servo", daemon=True)
        self.thread.start()

    def _clock(self) -> float:
        return time.monotonic() - self._start

    @property
    def ticks(self) -> int:
        """Servo ticks run."""
        return self.servo_clock.ticks

    @property
    def skipped(self) -> int:
        """Servo ticks skipped because the loop fell behind by more than ``CATCH_UP_S``."""
        return self.servo_clock.skipped

    def _serve(self) -> None:
        """Run the servo loop: a control step every ``per_control`` ticks, a force every tick."""
        clock = self.servo_clock
        clock.start()
        while self.transport.running():
            try:
                self._serve_tick(clock.ticks)
            except Exception:
                # The middleware closes its topics as it shuts down, between the check
                # above and a publish (rospy: "publish() to a closed topic"): the loop
                # ends quietly then; at any other time the error is real.
                if self.transport.running():
                    raise
                break
            clock.next()
        # Down: a driver renders the last force it was sent, so the last one is zero.
        try:
            self._send_force(np.zeros(3))
        except Exception:  # the middleware may be closed already (rospy)
            pass

    def _serve_tick(self, tick: int) -> None:
        """One servo tick: a control step every ``per_control``, the force, the setpoint."""
        if tick % self.per_control == 0:
            self._control()
        self._send_force(self.output.tick())
        if self.per_setpoint is not None and tick % self.per_setpoint == 0:
            setpoint = self.setpoint  # streamed: the stack's own rate, e.g. OFFBOARD's
            if setpoint is not None:
                self.uav.restamp(setpoint, self.transport)
                self.cmd.publish(setpoint)
                if self.heartbeat is not None:  # PX4: the heartbeat goes with each setpoint
                    self.heartbeat.publish(self.uav.heartbeat(self.transport))

    def _send_force(self, force: FloatArray) -> None:
        self.force.publish(
            self.device_preset.force_message(
                self.transport, self.W.T @ force, self.stylus.raw_position
            )
        )

    def _on_pose(self, msg: Any) -> None:
        self.pose = (self._clock(), self.stylus.pose(msg))

    def _on_button(self, msg: Any) -> None:
        if self.stylus.button(msg):
            self._on_arm(msg)

    def _on_odom(self, msg: Any) -> None:
        if self.uav.odom_type == PX4_ODOMETRY:
            position, v, heading = px4_state(msg)  # NED (or FRD) into ENU
            self.odom = (self._clock(), position, v, heading)
            return
        q = msg.pose.pose.orientation
        quaternion = (q.x, q.y, q.z, q.w)
        try:
            v = odometry_velocity(msg)  # its twist is in child_frame_id: into the world
            heading = yaw_of(quaternion)
        except ValueError:  # no orientation: the watchdog sees a non-finite state
            v, heading = np.full(3, np.nan), 0.0
        self.odom = (self._clock(), xyz(msg.pose.pose.position), v, heading)

    def _on_uav_pose(self, msg: Any) -> None:
        q = msg.pose.orientation
        try:
            heading = yaw_of((q.x, q.y, q.z, q.w))
        except ValueError:
            heading = math.nan
        now = self._clock()
        self._uav_pose = (now, xyz(msg.pose.position), heading)
        if self._pose_rate is not None:
            # Over the poses' own stamps (arrival times carry this process's jitter);
            # a publisher that stamps nothing is timed by arrival, from its first pose on.
            stamped = stamp_seconds(msg.header.stamp)
            if self._pose_clock is None:
                self._pose_clock = "stamp" if stamped > 0.0 else "arrival"
            t = stamped if self._pose_clock == "stamp" else time.monotonic()
            velocity = self._pose_rate.update(t, self._uav_pose[1])
            self._uav_velocity = None if velocity is None else (now, velocity)
        self._combine_state()

    def _on_uav_velocity(self, msg: Any) -> None:
        self._uav_velocity = (self._clock(), xyz(msg.twist.linear))
        self._combine_state()

    def _combine_state(self) -> None:
        pose, velocity = self._uav_pose, self._uav_velocity
        if pose is not None and velocity is not None:
            position = pose[1] if math.isfinite(pose[2]) else np.full(3, np.nan)
            self.odom = (
                min(pose[0], velocity[0]),
                position,
                velocity[1],
                pose[2] if math.isfinite(pose[2]) else 0.0,
            )

    def _on_arm(self, _msg: Any) -> None:
        refusal = self.handler.arm(self._clock())
        said = f"arm refused: {refusal}" if refusal else "armed"
        # One line per change of the outcome: a flood of re-arms (108,870 messages once
        # wrote 27,040 lines) says no more than its first.
        if said != self._last_arm:
            self._last_arm = said
            (self.transport.warn if refusal else self.transport.info)(
                f"safeteleop generator: {said}"
            )

    def _on_fault(self, t: float, fault: Fault, active: bool) -> None:
        if active:
            self._last_arm = None  # the next re-arm is news again
        detail = self.handler.details.get(fault) if active else None
        (self.transport.warn if active else self.transport.info)(
            f"safeteleop generator: {'' if active else 'cleared: '}{fault.value}"
            + (f" ({detail})" if detail else "")
        )

    def _control(self) -> None:
        now = self._clock()
        m = self.m
        pose, odom = self.pose, self.odom
        pose_age = now - pose[0] if pose else math.inf
        odom_age = now - odom[0] if odom else math.inf
        if odom:
            p, v = self.frame.to_scenario(odom[1], odom[2], m)
        else:
            p, v = np.zeros(m), np.zeros(m)
        d = self.W @ pose[1] if pose and not self.stylus.clutched else np.zeros(m)
        step = self.station.control(
            now,
            p,
            v,
            d,
            pose[0] if pose else -math.inf,
            state_arrival=odom[0] if odom else -math.inf,
        )
        x2d, F, F_ref = step.x2d, step.F, step.F_ref
        # What the UAV flies: the person's command, or with shared autonomy the filtered one.
        command = step.command if step.command is not None else x2d
        verdict = self.station.verdict
        fault = fault_code(verdict)
        refusing = refuses_setpoints(self.uav, odom is not None, verdict)
        if refusing != self.refusing:
            (self.transport.warn if refusing else self.transport.info)(
                "safeteleop generator: "
                + (
                    "UAV state stale or missing: no setpoints (the autopilot's own failsafe acts)"
                    if refusing
                    else "setpoints resumed"
                )
            )
            self.refusing = refusing
        self.diagnostics.report(
            fault,
            verdict.reason
            + ("; clutch held" if self.stylus.clutched else "")
            + ("; no setpoints" if refusing else ""),
            {
                **self.handler.summary(),
                "servo_ticks": self.ticks,
                "servo_ticks_skipped": self.skipped,
            },
        )
        heading = odom[3] if odom else 0.0
        setpoint = self.uav.command_message(
            self.transport, self.frame.command(command, heading, self.uav.command_frame)
        )
        self.setpoint = None if refusing else setpoint
        if self.per_setpoint is None and not refusing:
            self.cmd.publish(setpoint)
        h_min = float(step.h.min())
        values = [
            self.steps * self.scenario.dt,
            *p,
            *v,
            *x2d,
            *F_ref,
            *F,
            float(self.generator.energy),
            h_min,
            min(pose_age, 1e9),
            min(odom_age, 1e9),
            float(fault),
        ]
        state = self.transport.message("std_msgs/Float64MultiArray")
        state.data = [float(value) for value in values]
        self.state.publish(state)
        self.steps += 1


def start_node(
    kind: str, scenario: Scenario, condition: Condition | None, transport: Transport, **options: Any
) -> GeneratorNode | UavNode | OperatorNode:
    """Make node ``kind`` on ``transport``, with the transport's parameters applied.

    The node's parameters override the presets, by the same names in ROS 1
    (``_pose_topic:=/my/pose``) and ROS 2 (``-p pose_topic:=/my/pose``): the topics
    (``pose_topic``, ``force_topic``, ``odom_topic``, ``cmd_vel_topic``, ``state_topic``,
    ``uav_pose_topic``, ``velocity_topic``), ``scale``, ``axis_map``, ``home``,
    ``setpoint_rate_hz``, ``servo_rate_hz``, ``frame_origin``, ``frame_yaw_deg``, the
    UAV node's ``heading_deg``, and the names in a preset's topics: ``uav_name``
    (crazyswarm2's robot, ``cf1``) and ``device_namespace`` (a CRTK driver's, ``arm``).

    Parameters
    ----------
    kind : str
        ``generator``, ``uav`` or ``operator``.
    scenario : Scenario
        The experiment.
    condition : Condition or None
        The force law (generator only).
    transport : Transport
        The middleware.
    **options : Any
        Passed to the node's constructor (``device``, ``uav``, ``axis_map``, ``rate_hz``).

    Returns
    -------
    GeneratorNode or UavNode or OperatorNode
        The running node (its subscriptions, publishers and timers are live).

    Raises
    ------
    ValueError
        If ``kind`` is not a node, or a parameter is out of range.
    """
    if kind not in NODES:
        raise ValueError(f"node must be generator, uav or operator, got {kind!r}")
    device = options.get("device", DEVICES["generic"])
    uav = options.get("uav", UAVS["generic"])
    if transport.has_param("setpoint_rate_hz"):
        uav = replace(uav, setpoint_rate_hz=float(transport.param("setpoint_rate_hz")))
    if uav.robot_name is not None:  # crazyswarm2's robot: uav_name:=cf2
        uav = uav.named(str(transport.param("uav_name", uav.robot_name)))
    options["uav"] = uav
    if device.namespace is not None:  # a CRTK driver's namespace: device_namespace:=arm2
        device = device.named(str(transport.param("device_namespace", device.namespace)))
    topics = options.get("topics", Topics.for_presets(device, uav))
    overrides = {
        name: transport.param(f"{name}_topic", getattr(topics, name))
        for name in ("pose", "force", "odom", "cmd_vel", "state", "uav_pose", "velocity")
    }
    options["topics"] = Topics(**overrides)
    options["device"], options["axis_map"], home = device_parameters(
        transport, device, options.get("axis_map")
    )
    origin = numbers(transport.param("frame_origin", "0,0,0"), "frame_origin")
    yaw = math.radians(float(transport.param("frame_yaw_deg", 0.0)))
    if kind in ("generator", "uav"):
        options["frame"] = ScenarioFrame(tuple(origin), yaw)
    else:
        options.pop("uav", None)
    options["transport"] = transport
    if kind == "uav":
        for name in ("axis_map", "home", "device"):
            options.pop(name, None)
        options["heading"] = math.radians(float(transport.param("heading_deg", 0.0)))
        return UavNode(scenario, **options)
    if kind == "operator":
        return OperatorNode(scenario, **options)
    assert condition is not None
    if home is not None:  # home:=x,y,z (device frame, m) fixes the centre
        options["home"] = home
    if transport.has_param("servo_rate_hz"):
        options["servo_rate_hz"] = float(transport.param("servo_rate_hz"))
    return GeneratorNode(scenario, condition, **options)
