"""The bridge core: the generator, UAV and operator nodes over any ROS transport.

One implementation of the three nodes for ROS 1 (:mod:`safeteleop.apps.ros_bridge`,
rospy) and ROS 2 (:mod:`safeteleop.apps.ros2_bridge`, DDS): a node asks its
:class:`Transport` for messages by type name, subscriptions, publishers, timers,
parameters and a clock, and does everything else here — the stylus and its buttons, the
:class:`~safeteleop.loop.station.Station` (the force law, the watchdogs, the device's
output stage at the servo rate), the UAV's state from odometry or a pose and a velocity,
the setpoints of a UAV preset, the state and diagnostics topics. The topics, types and
behaviour are described in :mod:`safeteleop.apps.ros_bridge`; the ROS 2 naming and QoS in
:mod:`safeteleop.apps.ros2_bridge`.

Type names are written the ROS 1 way (``geometry_msgs/PoseStamped``); a ROS 2 transport
reads them as ``geometry_msgs/msg/PoseStamped``. The message objects of both transports
have the same fields (ROS 2's ``Header`` has no ``seq``, which nothing here uses).

Transport profiles (what a topic is for; each transport maps them to its own settings):

- publishers: ``stream`` (forces, setpoints, odometry, poses: the latest matters),
  ``sensor_data`` (a UAV stand-in's state where the real stack publishes it so, MAVROS),
  ``record`` (``/safeteleop/state``: every message matters), ``diagnostics``;
- subscriptions: ``latest`` (inputs sampled by a loop: only the newest is kept) and
  ``events`` (buttons, re-arm requests: none may be lost).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from safeteleop.apps.ros_devices import DEVICES, DevicePreset
from safeteleop.apps.ros_uavs import (
    IDENTITY_FRAME,
    UAVS,
    ScenarioFrame,
    UavPreset,
    odometry_velocity,
    yaw_matrix,
    yaw_of,
    yaw_quaternion,
)
from safeteleop.config.laws import Condition
from safeteleop.config.scenario import Scenario
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.faults import Fault
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import DoubleIntegrator
from safeteleop.loop.station import Station
from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    from safeteleop.apps.live.session import LiveSession

#: Order of the values in a ``/safeteleop/state`` message (m = scenario dimension).
STATE_FIELDS = (
    "t",
    "p[m]",
    "v[m]",
    "x2d[m]",
    "F_ref[m]",
    "F[m]",
    "energy",
    "h_min",
    "pose_age_s",
    "odom_age_s",
    "fault",
)
#: The ``fault`` field of a state message: 0 flying, else the sum of these bits
#: (:data:`NOT_ARMED`: input fresh again but not re-armed; :data:`WAITING`: no data yet).
FAULT_BITS = {
    Fault.STALE_STATE: 1,
    Fault.STALE_INPUT: 2,
    Fault.NONFINITE_STATE: 4,
    Fault.NONFINITE_INPUT: 8,
}
NOT_ARMED, WAITING = 16, 32
FAULT_NONE = 0
#: ``diagnostic_msgs/DiagnosticStatus`` levels (the same in ROS 1 and ROS 2).
DIAGNOSTIC_OK, DIAGNOSTIC_WARN = 0, 1
#: The topic a re-arm request (``std_msgs/Empty``) comes on.
ARM_TOPIC = "/safeteleop/arm"
#: The omni_common driver's button message.
BUTTON_TYPE = "omni_msgs/OmniButtonEvent"
#: The node kinds of a bridge.
NODES = ("generator", "uav", "operator")


class Publisher(Protocol):
    """A transport's publisher: ``publish(message)``."""

    def publish(self, message: Any) -> None:
        """Send ``message``."""


class Transport(Protocol):
    """What a bridge node needs of its middleware (ROS 1 or ROS 2).

    Each method is a thin call into the middleware; the nodes hold no middleware code.
    """

    #: ``"ROS 1"`` or ``"ROS 2"``, for messages.
    label: str

    def message(self, type_name: str) -> Any:
        """Return a new message of ``type_name`` (``package/Name``), every field default."""

    def stamp(self) -> Any:
        """Return the time now as a header stamp."""

    def subscribe(
        self, topic: str, type_name: str, callback: Callable[[Any], None], profile: str = "latest"
    ) -> None:
        """Call ``callback(message)`` for messages on ``topic``."""

    def publisher(self, topic: str, type_name: str, profile: str = "stream") -> Publisher:
        """Return a publisher of ``type_name`` on ``topic``."""

    def send_transform(self, transform: Any) -> None:
        """Broadcast a ``geometry_msgs/TransformStamped`` on ``/tf``."""

    def timer(self, period: float, callback: Callable[[], None]) -> None:
        """Call ``callback()`` every ``period`` seconds until shutdown."""

    def running(self) -> bool:
        """Return whether the node is still up (False once it is shutting down)."""

    def info(self, text: str) -> None:
        """Log ``text`` at info level."""

    def warn(self, text: str) -> None:
        """Log ``text`` at warning level."""

    def has_param(self, name: str) -> bool:
        """Return whether the node's parameter ``name`` is set."""

    def param(self, name: str, default: Any = None) -> Any:
        """Return the node's parameter ``name`` (``default`` when it is not set)."""


@dataclass(frozen=True)
class AxisMap:
    """Signed permutation from device axes to world axes.

    Parameters
    ----------
    spec : tuple of str
        For each world axis, ``"+x"``, ``"-z"``, …: the device axis it is.
    """

    spec: tuple[str, ...] = ("+x", "-z", "+y")

    def __post_init__(self) -> None:
        axes = []
        for entry in self.spec:
            if len(entry) != 2 or entry[0] not in "+-" or entry[1] not in "xyz":
                raise ValueError(f"axis_map entries must look like '+x' or '-z', got {entry!r}")
            axes.append(entry[1])
        if len(set(axes)) != len(axes):
            raise ValueError(f"axis_map must use each device axis once, got {self.spec!r}")

    def matrix(self, m: int) -> FloatArray:
        """Return ``W (m, 3)`` with ``world = W @ device``.

        Parameters
        ----------
        m : int
            World dimension.

        Returns
        -------
        numpy.ndarray
            The map.
        """
        W = np.zeros((m, 3))
        for i, entry in enumerate(self.spec[:m]):
            W[i, "xyz".index(entry[1])] = 1.0 if entry[0] == "+" else -1.0
        return W


@dataclass(frozen=True)
class Topics:
    """Topic names (all configurable; ``uav_pose`` and ``velocity``: a UAV without odometry)."""

    pose: str = "/phantom/pose"
    force: str = "/phantom/force_feedback"
    odom: str | None = "/uav/odom"
    cmd_vel: str = "/uav/cmd_vel"
    state: str = "/safeteleop/state"
    uav_pose: str | None = None
    velocity: str | None = None

    @classmethod
    def for_presets(cls, device: DevicePreset, uav: UavPreset = UAVS["generic"]) -> Topics:
        """Return the topics of a device preset and a UAV preset."""
        return cls(
            pose=device.pose_topic,
            force=device.force_topic,
            odom=uav.odom_topic,
            cmd_vel=uav.command_topic,
            uav_pose=uav.pose_topic,
            velocity=uav.velocity_topic,
        )


#: A servo loop this far behind (s) starts again from now instead of catching up.
CATCH_UP_S = 0.02


def servo_ticks(dt: float, rate_hz: float) -> tuple[float, int]:
    """Return the servo period and the ticks per control period ``dt``.

    Raises
    ------
    ValueError
        If ``rate_hz`` is not a finite number > 0, or ``dt`` is not a whole number
        (at least one) of its periods.
    """
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= 100_000):
        raise ValueError(f"servo_rate_hz must be in (0, 100000], got {rate_hz!r}")
    ticks = round(dt * rate_hz)
    if ticks < 1 or abs(dt * rate_hz - ticks) > 1e-6:
        raise ValueError(
            f"servo_rate_hz must fit a whole number of ticks in dt = {dt} s, "
            f"got {rate_hz!r} ({dt * rate_hz:g} ticks)"
        )
    return 1.0 / rate_hz, ticks


def setpoint_ticks(rate_hz: float | None, servo_period: float) -> int | None:
    """Return the servo ticks between streamed setpoints (None: one per control step).

    Raises
    ------
    ValueError
        If the rate is not a whole divisor of the servo rate.
    """
    if rate_hz is None:
        return None
    ticks = 1.0 / (servo_period * rate_hz) if math.isfinite(rate_hz) and rate_hz > 0 else 0.0
    if round(ticks) < 1 or abs(ticks - round(ticks)) > 1e-6:
        raise ValueError(
            f"setpoint_rate_hz must divide the servo rate "
            f"({1.0 / servo_period:g} Hz) a whole number of times, got {rate_hz!r}"
        )
    return round(ticks)


def _home(values: Sequence[float]) -> FloatArray:
    home = np.asarray(values, dtype=float)
    if home.shape != (3,) or not np.all(np.isfinite(home)):
        raise ValueError(f"home must be 3 finite numbers (device frame, m), got {values!r}")
    return home


def _vector(msg: Any) -> FloatArray:
    return np.array([msg.x, msg.y, msg.z])


class Stylus:
    """A driver's stylus as an input: its pose, home, clutch and buttons.

    One object for the generator node and ``fly --input ros``: a pose (the driver's
    units) becomes a displacement from the home (device frame, m); the home is the
    first pose unless given; with the omni buttons, the white one is a clutch (zero
    displacement while held, the new home where it is let go) and the grey one asks for
    a re-arm.

    Parameters
    ----------
    device : DevicePreset
        The driver's unit (``scale``).
    home : sequence of float, optional
        The fixed home (device frame, m).
    log : callable, optional
        ``log(message)`` for the home and clutch events.
    """

    def __init__(
        self, device: DevicePreset, home: Sequence[float] | None = None, log: Any = None
    ) -> None:
        self.scale = device.scale
        self.home = None if home is None else _home(home)
        self.raw_position = np.zeros(3)  # the last pose, in the driver's units
        self.clutched = False
        self._log = log or (lambda _message: None)

    def pose(self, msg: Any) -> FloatArray:
        """Take a ``PoseStamped``; return the displacement from home (device frame, m)."""
        self.raw_position = _vector(msg.pose.position)
        position = self.raw_position * self.scale
        if self.home is None:
            self.home = position
            self._log(
                "home at the first pose, "
                f"{np.array2string(position, precision=4)} (device frame, m)"
            )
        return position - self.home

    def button(self, msg: Any) -> bool:
        """Take an ``OmniButtonEvent``; return whether it asks for a re-arm (grey)."""
        held = bool(msg.white_button)
        if self.clutched and not held:  # let go: here is the new centre
            self.home = self.raw_position * self.scale
        if held != self.clutched:
            self._log("clutch " + ("held: command zero" if held else "released: new home"))
        self.clutched = held
        return bool(msg.grey_button)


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
        Watchdog timeouts, s.
    device : DevicePreset
        The driver's force type, pose unit and buttons
        (:data:`~safeteleop.apps.ros_devices.DEVICES`). With buttons, the grey one re-arms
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
        (:data:`~safeteleop.apps.ros_uavs.UAVS`). A preset with ``refuse_stale``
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
        stale_odom_s: float = 0.1,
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
        self.generator = condition.law.create(scenario.barriers, scenario.dt, scenario.K)
        self.W = axis_map.matrix(self.m)
        self.stylus = Stylus(
            device, home, lambda message: transport.info(f"safeteleop generator: {message}")
        )
        self.stale_pose_s = stale_pose_s
        self.stale_odom_s = stale_odom_s
        rate = self.device.servo_rate_hz if servo_rate_hz is None else servo_rate_hz
        self.servo_period, self.per_control = servo_ticks(scenario.dt, rate)
        policy = replace(scenario.faults, stale_input_s=stale_pose_s, stale_state_s=stale_odom_s)
        # The station of the simulation and the live loop; its output ticks at the servo rate.
        self.station = Station(
            self.generator,
            self.device,
            scenario.barriers,
            self.m,
            policy,
            on_fault=self._on_fault,
            period=self.servo_period,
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
        self.device_preset = device
        self.fault = FAULT_NONE
        self.reason = "waiting for the stylus pose and the odometry"
        self.steps = 0
        self._start = time.monotonic()
        if topics.odom is None and (topics.uav_pose is None or topics.velocity is None):
            raise ValueError(
                "the UAV state needs an odometry topic, or a pose and a velocity topic"
            )
        transport.subscribe(ARM_TOPIC, "std_msgs/Empty", self._on_arm, "events")
        transport.subscribe(topics.pose, "geometry_msgs/PoseStamped", self._on_pose)
        if topics.odom is not None:
            transport.subscribe(topics.odom, "nav_msgs/Odometry", self._on_odom)
        else:
            assert topics.uav_pose is not None and topics.velocity is not None
            transport.subscribe(topics.uav_pose, "geometry_msgs/PoseStamped", self._on_uav_pose)
            transport.subscribe(
                topics.velocity, "geometry_msgs/TwistStamped", self._on_uav_velocity
            )
        if device.button_topic is not None:
            transport.subscribe(device.button_topic, BUTTON_TYPE, self._on_button, "events")
        self.cmd = transport.publisher(topics.cmd_vel, uav.command_type)
        self.force = transport.publisher(topics.force, device.force_type)
        self.state = transport.publisher(topics.state, "std_msgs/Float64MultiArray", "record")
        self.diagnostics = transport.publisher(
            "/diagnostics", "diagnostic_msgs/DiagnosticArray", "diagnostics"
        )
        #: Servo ticks run and ticks skipped because the loop fell behind by > 20 ms.
        self.ticks = 0
        self.skipped = 0
        self.thread = threading.Thread(target=self._serve, name="safeteleop servo", daemon=True)
        self.thread.start()

    def _clock(self) -> float:
        return time.monotonic() - self._start

    def _serve(self) -> None:
        """Run the servo loop: a control step every ``per_control`` ticks, a force every tick."""
        period = self.servo_period
        deadline = time.monotonic()
        while self.transport.running():
            if self.ticks % self.per_control == 0:
                self._control()
            force = self.output.tick()
            self.force.publish(
                self.device_preset.force_message(
                    self.transport, self.W.T @ force, self.stylus.raw_position
                )
            )
            if self.per_setpoint is not None and self.ticks % self.per_setpoint == 0:
                setpoint = self.setpoint  # streamed: the stack's own rate, e.g. OFFBOARD's
                if setpoint is not None:
                    setpoint.header.stamp = self.transport.stamp()
                    self.cmd.publish(setpoint)
            self.ticks += 1
            deadline += period
            late = time.monotonic() - deadline
            if late < 0:
                time.sleep(-late)
            elif late > CATCH_UP_S:  # a stall: start again from now, no burst of ticks
                self.skipped += int(late / period)
                deadline = time.monotonic()
        # Down: a driver renders the last force it was sent, so the last one is zero.
        try:
            self.force.publish(
                self.device_preset.force_message(
                    self.transport, np.zeros(3), self.stylus.raw_position
                )
            )
        except Exception:  # the middleware may be closed already (rospy)
            pass

    def _on_pose(self, msg: Any) -> None:
        self.pose = (self._clock(), self.stylus.pose(msg))

    def _on_button(self, msg: Any) -> None:
        if self.stylus.button(msg):
            self._on_arm(msg)

    def _on_odom(self, msg: Any) -> None:
        q = msg.pose.pose.orientation
        quaternion = (q.x, q.y, q.z, q.w)
        try:
            v = odometry_velocity(msg)  # its twist is in child_frame_id: into the world
            heading = yaw_of(quaternion)
        except ValueError:  # no orientation: the watchdog sees a non-finite state
            v, heading = np.full(3, np.nan), 0.0
        self.odom = (self._clock(), _vector(msg.pose.pose.position), v, heading)

    def _on_uav_pose(self, msg: Any) -> None:
        q = msg.pose.orientation
        try:
            heading = yaw_of((q.x, q.y, q.z, q.w))
        except ValueError:
            heading = math.nan
        self._uav_pose = (self._clock(), _vector(msg.pose.position), heading)
        self._combine_state()

    def _on_uav_velocity(self, msg: Any) -> None:
        self._uav_velocity = (self._clock(), _vector(msg.twist.linear))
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
        (self.transport.warn if refusal else self.transport.info)(
            "safeteleop generator: " + (f"arm refused: {refusal}" if refusal else "armed")
        )

    def _on_fault(self, t: float, fault: Fault, active: bool) -> None:
        (self.transport.warn if active else self.transport.info)(
            f"safeteleop generator: {'' if active else 'cleared: '}{fault.value}"
        )

    def _report(self, fault: int, reason: str) -> None:
        if fault == self.fault and reason == self.reason:
            return
        array = self.transport.message("diagnostic_msgs/DiagnosticArray")
        array.header.stamp = self.transport.stamp()
        status = self.transport.message("diagnostic_msgs/DiagnosticStatus")
        status.level = DIAGNOSTIC_OK if fault == FAULT_NONE else DIAGNOSTIC_WARN
        status.name = "safeteleop generator"
        status.message = reason or "ok"
        values = {
            **self.handler.summary(),
            "servo_ticks": self.ticks,
            "servo_ticks_skipped": self.skipped,
        }
        status.values = [self._key_value(key, value) for key, value in values.items()]
        array.status = [status]
        self.diagnostics.publish(array)
        self.fault = fault
        self.reason = reason

    def _key_value(self, key: str, value: Any) -> Any:
        pair = self.transport.message("diagnostic_msgs/KeyValue")
        pair.key, pair.value = key, str(value)
        return pair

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
        fault = sum(FAULT_BITS[f] for f in verdict.active)
        if not verdict.enabled and not verdict.active:
            fault = WAITING if verdict.waiting else NOT_ARMED
        # A stack that has its own failsafe (PX4 leaves OFFBOARD without setpoints) gets
        # none while the state is stale; any other gets the safe state, a zero command.
        refusing = self.uav.refuse_stale and (
            odom is None or bool(verdict.active & {Fault.STALE_STATE, Fault.NONFINITE_STATE})
        )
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
        self._report(
            fault,
            verdict.reason
            + ("; clutch held" if self.stylus.clutched else "")
            + ("; no setpoints" if refusing else ""),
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


class UavNode:
    """The double-integrator UAV with the paper's controller, as a ROS node.

    It plays the UAV side of a preset (:data:`~safeteleop.apps.ros_uavs.UAVS`): the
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
            None
            if odom_topic is None
            else transport.publisher(odom_topic, "nav_msgs/Odometry", profile)
        )
        self.pose: Publisher | None = None
        self.velocity: Publisher | None = None
        if topics.uav_pose is not None and topics.velocity is not None:
            self.pose = transport.publisher(topics.uav_pose, "geometry_msgs/PoseStamped", profile)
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
        make = self.transport.message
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
        qx, qy, qz, qw = self.orientation
        if self.odom is not None:  # REP 105: the twist in the body frame (child_frame_id)
            odom = make("nav_msgs/Odometry")
            odom.header.stamp = stamp
            odom.header.frame_id = world
            odom.child_frame_id = body
            position = odom.pose.pose.position
            position.x, position.y, position.z = p
            q = odom.pose.pose.orientation
            q.x, q.y, q.z, q.w = qx, qy, qz, qw
            twist = odom.twist.twist.linear
            twist.x, twist.y, twist.z = yaw_matrix(self.heading).T @ v_world
            self.odom.publish(odom)
        if self.pose is not None and self.velocity is not None:
            pose = make("geometry_msgs/PoseStamped")
            pose.header.stamp = stamp
            pose.header.frame_id = world
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
            q = pose.pose.orientation
            q.x, q.y, q.z, q.w = qx, qy, qz, qw
            self.pose.publish(pose)
            velocity = make("geometry_msgs/TwistStamped")
            velocity.header = pose.header
            velocity.twist.linear.x, velocity.twist.linear.y, velocity.twist.linear.z = v_world
            self.velocity.publish(velocity)
        transform = make("geometry_msgs/TransformStamped")
        transform.header.stamp = stamp
        transform.header.frame_id = world
        transform.child_frame_id = body
        translation = transform.transform.translation
        translation.x, translation.y, translation.z = p
        rotation = transform.transform.rotation
        rotation.x, rotation.y, rotation.z, rotation.w = qx, qy, qz, qw
        self.transport.send_transform(transform)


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
        pose = self.transport.message("geometry_msgs/PoseStamped")
        pose.header.stamp = self.transport.stamp()
        pose.header.frame_id = "device"
        position = (self.home + self.W.T @ d) / self.device_preset.scale
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = position
        pose.pose.orientation.w = 1.0
        self.pose.publish(pose)


def start_node(
    kind: str, scenario: Scenario, condition: Condition | None, transport: Transport, **options: Any
) -> GeneratorNode | UavNode | OperatorNode:
    """Make node ``kind`` on ``transport``, with the transport's parameters applied.

    The node's parameters override the presets, by the same names in ROS 1
    (``_pose_topic:=/my/pose``) and ROS 2 (``-p pose_topic:=/my/pose``): the topics
    (``pose_topic``, ``force_topic``, ``odom_topic``, ``cmd_vel_topic``, ``state_topic``,
    ``uav_pose_topic``, ``velocity_topic``), ``scale``, ``axis_map``, ``home``,
    ``setpoint_rate_hz``, ``servo_rate_hz``, ``frame_origin``, ``frame_yaw_deg`` and the
    UAV node's ``heading_deg``.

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
    options["uav"] = uav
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


def device_parameters(
    transport: Transport,
    device: DevicePreset,
    axis_map: AxisMap | None,
) -> tuple[DevicePreset, AxisMap, list[float] | None]:
    """Return the device preset, axes and home with the node's parameters applied.

    ``scale`` (metres per pose unit), ``axis_map`` (``+x,+y,+z``) and ``home`` (``x,y,z``,
    device frame, m; None: the first pose), for the nodes and ``fly --input ros``.

    Raises
    ------
    ValueError
        If ``scale`` is not a finite number > 0, or ``axis_map``/``home`` do not parse.
    """
    spec = ",".join((axis_map or AxisMap(device.axis_map)).spec)
    axes = AxisMap(tuple(str(transport.param("axis_map", spec)).split(",")))
    scale = float(transport.param("scale", device.scale))
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    home = numbers(transport.param("home"), "home") if transport.has_param("home") else None
    return replace(device, scale=scale), axes, home


def numbers(value: Any, name: str) -> list[float]:
    """Parse a parameter given as ``x,y,z`` (a string) or a list.

    Raises
    ------
    ValueError
        If an item is not a number.
    """
    items = value.split(",") if isinstance(value, str) else value
    try:
        return [float(item) for item in items]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers separated by commas, got {value!r}") from None


def feed_live_session(
    session: LiveSession,
    transport: Transport,
    device: DevicePreset = DEVICES["generic"],
    axis_map: AxisMap | None = None,
) -> None:
    """Feed a live session (``safeteleop fly --input ros``) from a haptic device.

    The stylus pose (the preset's pose topic, in its unit, from its home: the first pose
    unless ``home`` fixes it) becomes the session's input, and after every servo tick the
    session's device output (limited, ramped, zero in the safe state) is published as the
    preset's force message, both through the preset's axis map. The servo loop only
    signals; a thread publishes the newest force, so a tick it misses while the machine
    is busy is covered by the next one (a driver renders only the latest force, and the
    loop never waits on the middleware). The generator node's
    parameters apply (``pose_topic``, ``force_topic``, ``axis_map``, ``scale``, ``home``),
    and so do the omni buttons (grey re-arms, white clutches).

    Parameters
    ----------
    session : LiveSession
        The session to feed (its input channel and device output).
    transport : Transport
        The middleware.
    device : DevicePreset
        The driver (:data:`~safeteleop.apps.ros_devices.DEVICES`).
    axis_map : AxisMap, optional
        Device ↔ world axes (default: the preset's, or the ``axis_map`` parameter).
    """
    device, axes, home = device_parameters(transport, device, axis_map)
    topics = Topics.for_presets(device)
    W = axes.matrix(session.dim)
    stylus = Stylus(device, home, lambda message: transport.info(f"safeteleop fly: {message}"))
    source = "ros2" if transport.label == "ROS 2" else "ros"

    def on_pose(msg: Any) -> None:
        d = stylus.pose(msg)
        session.input.update(np.zeros(session.dim) if stylus.clutched else W @ d, source)

    def on_button(msg: Any) -> None:
        if stylus.button(msg):
            session.request(arm=True)

    transport.subscribe(
        transport.param("pose_topic", topics.pose), "geometry_msgs/PoseStamped", on_pose
    )
    if device.button_topic is not None:
        transport.subscribe(device.button_topic, BUTTON_TYPE, on_button, "events")
    publisher = transport.publisher(transport.param("force_topic", topics.force), device.force_type)
    ticked = threading.Event()
    session.on_servo = lambda _force: ticked.set()  # the loop only signals; this publishes

    def feed() -> None:
        while not session.stop_event.is_set():
            if ticked.wait(timeout=0.1):
                ticked.clear()
                publisher.publish(
                    device.force_message(
                        transport, W.T @ session.output.force_n, stylus.raw_position
                    )
                )

    threading.Thread(target=feed, daemon=True).start()


def supervise(
    processes: Sequence[Any], required: Sequence[Any] | None = None, grace_s: float = 20.0
) -> int:
    """Wait for launched processes; on SIGINT or SIGTERM stop every one of them.

    Each process leads its own process group (``start_new_session=True``: roslaunch and
    its nodes, or one ROS 2 node), so a signal to the launcher alone reaches them only
    through here: each is given SIGINT (its own clean shutdown). When a required process
    ends, the others are stopped too. The launcher returns only once no process of any
    group is left, escalating to SIGINT again, SIGTERM and SIGKILL after ``grace_s``
    each (a process that ignores SIGINT is still stopped).

    Parameters
    ----------
    processes : sequence of subprocess.Popen
        The launched processes.
    required : sequence of subprocess.Popen, optional
        Those whose end ends the launch (default: all).
    grace_s : float
        How long each escalation step waits, s.

    Returns
    -------
    int
        The exit status of the first required process to end, or 128 plus the signal
        that stopped the launcher.
    """
    import os
    import signal

    watched = list(processes if required is None else required)
    received: list[int] = []

    def stop_all() -> None:
        for process in processes:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)

    def forward(signum: int, _frame: object) -> None:
        received.append(signum)
        stop_all()

    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    code = 1
    try:
        while not received:  # a signal (every process already told): the escalation below
            ended = [process.poll() for process in watched]
            if any(status is not None for status in ended):
                code = next(status for status in ended if status is not None)
                stop_all()  # a required one ended by itself: the others go too
                break
            time.sleep(0.1)
    finally:
        for process in processes:
            for escalation in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
                if _group_gone(process, grace_s):
                    break
                try:
                    os.killpg(process.pid, escalation)
                except ProcessLookupError:
                    break
            process.wait()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return 128 + received[0] if received else code


def _group_gone(leader: Any, timeout_s: float) -> bool:
    """Return whether no process of ``leader``'s group is left, waiting up to ``timeout_s``.

    The leader is reaped as it ends (a zombie still counts as a member of its group).
    """
    import os

    group = leader.pid
    deadline = time.monotonic() + timeout_s
    while True:
        leader.poll()
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return True
        except PermissionError:  # pragma: no cover - a group we may not signal
            return False
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.1)
