"""ROS 1 bridge: the haptic generator between a haptic device and a UAV, as the paper ran it.

Three nodes, each its own process (``safeteleop ros NODE``):

- ``generator`` subscribes to the stylus pose (``geometry_msgs/PoseStamped``, metres,
  default ``/phantom/pose``, the Touch driver convention) and the UAV odometry
  (``nav_msgs/Odometry``, ``/uav/odom``); every ``dt`` it maps the pose to a stylus
  displacement in world axes, computes ``x2d`` with the device model and the force with
  the chosen generator, and publishes the commanded velocity (``geometry_msgs/Twist``,
  ``/uav/cmd_vel``), the device force (``geometry_msgs/WrenchStamped``, newtons, in the
  device frame, ``/phantom/force_feedback``), its state for plotting
  (``std_msgs/Float64MultiArray`` on ``/safeteleop/state``, layout in
  :data:`STATE_FIELDS`) and watchdog status (``diagnostic_msgs/DiagnosticArray`` on
  ``/diagnostics``).
- ``uav`` is the double integrator with the paper's controller: it samples ``cmd_vel``
  every ``dt``, holds ``u_ref = (x2d − v)/dt``, integrates exactly at ``rate`` Hz, and
  publishes odometry and the ``world → uav`` transform.
- ``operator`` is the simulated operator as a device: it feels the force topic and
  publishes the stylus pose.

The force stream runs at the device's servo rate (1 kHz for the Touch; private parameter
``_servo_rate_hz``): every tick of the device's output stage
(:class:`~safeteleop.loop.device.ForceOutput`: clamp, rate limit, ramps, exactly as in
simulation) is published, with a control step every ``dt`` of ticks, so the driver's
servo loop renders a smooth force rather than 50 ms steps. The stylus home (zero
displacement) is the first pose received unless ``_home:=x,y,z`` (device frame, m) fixes it.

Watchdogs (:mod:`safeteleop.loop.faults`, the same handler as the simulation and the live
loop): odometry older than ``stale_odom_s`` (0.1 s) or non-finite, or a stylus pose
older than ``stale_pose_s`` (0.5 s) or non-finite → zero command and the force ramped
to zero (:class:`~safeteleop.loop.device.ForceOutput` at the node's rate). Recovery needs
fresh data, and after a pose fault a re-arm: a ``std_msgs/Empty`` on
``/safeteleop/arm`` with the stylus at rest. Faults are logged and published as
diagnostics, with their counts. The ``uav`` node zeroes a command older than 0.5 s.

Devices: ``device`` (:data:`~safeteleop.apps.ros_devices.DEVICES`) sets the driver's pose
and force topics, its force message type (``WrenchStamped``, ``omni_msgs/OmniFeedback``,
``geomagic_control/DeviceFeedback``), its pose unit and axes, and its buttons (omni: grey
re-arms, white clutches); private parameters override each (``_axis_map``, ``_scale``).

UAVs: ``uav`` (:data:`~safeteleop.apps.ros_uavs.UAVS`) sets the setpoint topic, type,
frame and rate (MAVROS: ``TwistStamped`` in ENU, streamed; hector: ``Twist`` in the yaw
frame) and the state topics (odometry, or MAVROS's pose + ``velocity_local``);
:class:`~safeteleop.apps.ros_uavs.ScenarioFrame` (``_frame_origin``, ``_frame_yaw_deg``)
places the scenario in the UAV's world frame. A preset that refuses stale state (MAVROS)
gets no setpoint while the state is stale, so the autopilot's own failsafe acts.

Axes: ``axis_map`` gives, for each world axis, the device axis and sign it comes from
(default ``("+x", "-z", "+y")``: the Touch's x is world x, pushing the stylus away from
you (−z) flies forward (+y), up is up). Forces are mapped back with the inverse.

ROS 1 comes from Debian (``apt-get install ros-core python3-rospy python3-geometry-msgs
python3-nav-msgs python3-tf2-ros``); its Python packages live in
``/usr/lib/python3/dist-packages``, which is appended to ``sys.path`` when needed.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from safeteleop.apps.driver_messages import message_class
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
from safeteleop.apps.rospy_env import import_rospy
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
STATE_FIELDS = ("t", "p[m]", "v[m]", "x2d[m]", "F_ref[m]", "F[m]", "energy", "h_min",
                "pose_age_s", "odom_age_s", "fault")
#: The ``fault`` field of a state message: 0 flying, else the sum of these bits
#: (:data:`NOT_ARMED`: input fresh again but not re-armed; :data:`WAITING`: no data yet).
FAULT_BITS = {Fault.STALE_STATE: 1, Fault.STALE_INPUT: 2, Fault.NONFINITE_STATE: 4,
              Fault.NONFINITE_INPUT: 8}
NOT_ARMED, WAITING = 16, 32
FAULT_NONE = 0


#: How long a node waits for the ROS master at start before it gives up, s.
MASTER_TIMEOUT_S = 5.0


def wait_for_master(timeout_s: float = MASTER_TIMEOUT_S) -> str:
    """Return the master's URI once it answers; give up after ``timeout_s``.

    ``rospy.init_node`` waits for the master forever and, while it waits, ignores
    Ctrl-C; this asks the master first (``getPid`` over XML-RPC, each try bounded).

    Parameters
    ----------
    timeout_s : float
        How long to keep asking, s.

    Returns
    -------
    str
        ``ROS_MASTER_URI`` (default ``http://localhost:11311``).

    Raises
    ------
    ConnectionError
        No master answered in time.
    """
    import os
    import xmlrpc.client

    uri = os.environ.get("ROS_MASTER_URI", "http://localhost:11311")

    class Bounded(xmlrpc.client.Transport):
        def make_connection(self, host: Any) -> Any:
            connection = super().make_connection(host)
            connection.timeout = 1.0
            return connection

    deadline = time.monotonic() + timeout_s
    reason = "no answer"
    while True:
        try:
            answer: Any = xmlrpc.client.ServerProxy(uri, transport=Bounded()).getPid(
                "/safeteleop")
            if isinstance(answer, list | tuple) and answer and answer[0] == 1:
                return uri
            reason = f"getPid answered {answer!r}"
        except (OSError, xmlrpc.client.Error, ValueError) as error:
            reason = str(error) or type(error).__name__
        if time.monotonic() >= deadline:
            raise ConnectionError(f"no ROS master answered at {uri} within {timeout_s:g} s "
                                  f"({reason}); start roscore or set ROS_MASTER_URI")
        time.sleep(0.25)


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
        return cls(pose=device.pose_topic, force=device.force_topic, odom=uav.odom_topic,
                   cmd_vel=uav.command_topic, uav_pose=uav.pose_topic,
                   velocity=uav.velocity_topic)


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
        raise ValueError(f"servo_rate_hz must fit a whole number of ticks in dt = {dt} s, "
                         f"got {rate_hz!r} ({dt * rate_hz:g} ticks)")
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
        raise ValueError(f"setpoint_rate_hz must divide the servo rate "
                         f"({1.0 / servo_period:g} Hz) a whole number of times, got {rate_hz!r}")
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

    def __init__(self, device: DevicePreset, home: Sequence[float] | None = None,
                 log: Any = None) -> None:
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
            self._log("home at the first pose, "
                      f"{np.array2string(position, precision=4)} (device frame, m)")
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
    """

    def __init__(self, scenario: Scenario, condition: Condition, topics: Topics = Topics(),
                 axis_map: AxisMap = AxisMap(), home: Sequence[float] | None = None,
                 stale_pose_s: float = 0.5, stale_odom_s: float = 0.1,
                 device: DevicePreset = DEVICES["generic"],
                 servo_rate_hz: float | None = None, uav: UavPreset = UAVS["generic"],
                 frame: ScenarioFrame = IDENTITY_FRAME) -> None:
        rospy = import_rospy()
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
        from nav_msgs.msg import Odometry
        from std_msgs.msg import Float64MultiArray

        self.rospy = rospy
        self.scenario = scenario
        self.m = scenario.dim
        self.device = scenario.device
        self.generator = condition.law.create(scenario.barriers, scenario.dt, scenario.K)
        self.W = axis_map.matrix(self.m)
        self.stylus = Stylus(device, home, lambda message: rospy.loginfo(
            "safeteleop generator: %s", message))
        self.stale_pose_s = stale_pose_s
        self.stale_odom_s = stale_odom_s
        rate = self.device.servo_rate_hz if servo_rate_hz is None else servo_rate_hz
        self.servo_period, self.per_control = servo_ticks(scenario.dt, rate)
        policy = replace(scenario.faults, stale_input_s=stale_pose_s, stale_state_s=stale_odom_s)
        # The station of the simulation and the live loop; its output ticks at the servo rate.
        self.station = Station(self.generator, self.device, scenario.barriers, self.m, policy,
                               on_fault=self._on_fault, period=self.servo_period)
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
        self._messages = (WrenchStamped, Float64MultiArray, DiagnosticArray)
        from std_msgs.msg import Empty

        rospy.Subscriber("/safeteleop/arm", Empty, self._on_arm, queue_size=1)
        rospy.Subscriber(topics.pose, PoseStamped, self._on_pose, queue_size=1,
                         tcp_nodelay=True)
        if topics.odom is not None:
            rospy.Subscriber(topics.odom, Odometry, self._on_odom, queue_size=1,
                             tcp_nodelay=True)
        else:
            if topics.uav_pose is None or topics.velocity is None:
                raise ValueError("the UAV state needs an odometry topic, or a pose and a "
                                 "velocity topic")
            rospy.Subscriber(topics.uav_pose, PoseStamped, self._on_uav_pose, queue_size=1,
                             tcp_nodelay=True)
            rospy.Subscriber(topics.velocity, TwistStamped, self._on_uav_velocity,
                             queue_size=1, tcp_nodelay=True)
        if device.button_topic is not None:
            rospy.Subscriber(device.button_topic,
                             message_class("omni_msgs/OmniButtonEvent"), self._on_button,
                             queue_size=10)
        self.cmd = rospy.Publisher(topics.cmd_vel, uav.command_class(), queue_size=1,
                                   tcp_nodelay=True)
        self.force = rospy.Publisher(topics.force, device.message_type(), queue_size=1,
                                     tcp_nodelay=True)
        self.state = rospy.Publisher(topics.state, Float64MultiArray, queue_size=100)
        self.diagnostics = rospy.Publisher("/diagnostics", DiagnosticArray, queue_size=10)
        #: Servo ticks run and ticks skipped because the loop fell behind by > 20 ms.
        self.ticks = 0
        self.skipped = 0
        self.thread = threading.Thread(target=self._serve, name="safeteleop servo",
                                       daemon=True)
        self.thread.start()

    def _clock(self) -> float:
        return time.monotonic() - self._start

    def _serve(self) -> None:
        """Run the servo loop: a control step every ``per_control`` ticks, a force every tick."""
        period = self.servo_period
        deadline = time.monotonic()
        while not self.rospy.is_shutdown():
            if self.ticks % self.per_control == 0:
                self._control()
            force = self.output.tick()
            self.force.publish(self.device_preset.force_message(self.W.T @ force,
                                                                self.stylus.raw_position))
            if self.per_setpoint is not None and self.ticks % self.per_setpoint == 0:
                setpoint = self.setpoint  # streamed: the stack's own rate, e.g. OFFBOARD's
                if setpoint is not None:
                    setpoint.header.stamp = self.rospy.Time.now()
                    self.cmd.publish(setpoint)
            self.ticks += 1
            deadline += period
            late = time.monotonic() - deadline
            if late < 0:
                time.sleep(-late)
            elif late > CATCH_UP_S:  # a stall: start again from now, no burst of ticks
                self.skipped += int(late / period)
                deadline = time.monotonic()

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
            self.odom = (min(pose[0], velocity[0]), position, velocity[1],
                         pose[2] if math.isfinite(pose[2]) else 0.0)

    def _on_arm(self, _msg: Any) -> None:
        refusal = self.handler.arm(self._clock())
        (self.rospy.logwarn if refusal else self.rospy.loginfo)(
            "safeteleop generator: %s", f"arm refused: {refusal}" if refusal else "armed")

    def _on_fault(self, t: float, fault: Fault, active: bool) -> None:
        (self.rospy.logwarn if active else self.rospy.loginfo)(
            "safeteleop generator: %s%s", "" if active else "cleared: ", fault.value)

    def _report(self, fault: int, reason: str) -> None:
        if fault == self.fault and reason == self.reason:
            return
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        level = DiagnosticStatus.OK if fault == FAULT_NONE else DiagnosticStatus.WARN
        array = self._messages[2]()
        array.header.stamp = self.rospy.Time.now()
        status = DiagnosticStatus(level=level, name="safeteleop generator",
                                  message=reason or "ok")
        status.values = [KeyValue(key=k, value=str(v))
                         for k, v in self.handler.summary().items()]
        status.values += [KeyValue(key="servo_ticks", value=str(self.ticks)),
                          KeyValue(key="servo_ticks_skipped", value=str(self.skipped))]
        array.status.append(status)
        self.diagnostics.publish(array)
        self.fault = fault
        self.reason = reason

    def _control(self) -> None:
        _, Float64MultiArray, _ = self._messages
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
        step = self.station.control(now, p, v, d, pose[0] if pose else -math.inf,
                                    state_arrival=odom[0] if odom else -math.inf)
        x2d, F, F_ref = step.x2d, step.F, step.F_ref
        # What the UAV flies: the person's command, or with shared autonomy the filtered one.
        command = step.command if step.command is not None else x2d
        verdict = self.station.verdict
        fault = sum(FAULT_BITS[f] for f in verdict.active)
        if not verdict.enabled and not verdict.active:
            fault = WAITING if verdict.waiting else NOT_ARMED
        # A stack that has its own failsafe (PX4 leaves OFFBOARD without setpoints) gets
        # none while the state is stale; any other gets the safe state, a zero command.
        refusing = self.uav.refuse_stale and (odom is None or bool(
            verdict.active & {Fault.STALE_STATE, Fault.NONFINITE_STATE}))
        if refusing != self.refusing:
            (self.rospy.logwarn if refusing else self.rospy.loginfo)(
                "safeteleop generator: %s", "UAV state stale or missing: no setpoints "
                "(the autopilot's own failsafe acts)" if refusing else "setpoints resumed")
            self.refusing = refusing
        self._report(fault, verdict.reason + ("; clutch held" if self.stylus.clutched else "")
                     + ("; no setpoints" if refusing else ""))
        heading = odom[3] if odom else 0.0
        setpoint = self.uav.command_message(
            self.frame.command(command, heading, self.uav.command_frame),
            self.rospy.Time.now())
        self.setpoint = None if refusing else setpoint
        if self.per_setpoint is None and not refusing:
            self.cmd.publish(setpoint)
        h_min = float(step.h.min())
        values = [self.steps * self.scenario.dt, *p, *v, *x2d, *F_ref, *F,
                  float(self.generator.energy), h_min, min(pose_age, 1e9),
                  min(odom_age, 1e9), float(fault)]
        self.state.publish(Float64MultiArray(data=values))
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
    """

    def __init__(self, scenario: Scenario, topics: Topics = Topics(), rate_hz: float = 200.0,
                 stale_cmd_s: float = 0.5, uav: UavPreset = UAVS["generic"],
                 frame: ScenarioFrame = IDENTITY_FRAME, heading: float = 0.0) -> None:
        rospy = import_rospy()
        import tf2_ros
        from geometry_msgs.msg import PoseStamped, TransformStamped, TwistStamped
        from nav_msgs.msg import Odometry

        self.rospy = rospy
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
        self._types = (Odometry, TransformStamped, PoseStamped, TwistStamped)
        rospy.Subscriber(topics.cmd_vel, uav.command_class(), self._on_cmd, queue_size=1,
                         tcp_nodelay=True)
        odom_topic = topics.odom or uav.body_odom_topic
        self.odom = (None if odom_topic is None else
                     rospy.Publisher(odom_topic, Odometry, queue_size=1, tcp_nodelay=True))
        self.pose = self.velocity = None
        if topics.uav_pose is not None and topics.velocity is not None:
            self.pose = rospy.Publisher(topics.uav_pose, PoseStamped, queue_size=1,
                                        tcp_nodelay=True)
            self.velocity = rospy.Publisher(topics.velocity, TwistStamped, queue_size=1,
                                            tcp_nodelay=True)
        self.tf = tf2_ros.TransformBroadcaster()
        self.timer = rospy.Timer(rospy.Duration.from_sec(self.period), self._tick)

    def _on_cmd(self, msg: Any) -> None:
        x2d = self.frame.from_command(self.uav.read_command(msg), self.m, self.heading,
                                      self.uav.command_frame)
        self.command = (time.monotonic(), x2d)

    def _tick(self, _event: Any) -> None:
        Odometry, TransformStamped, PoseStamped, TwistStamped = self._types
        if self.ticks % self.per_control == 0:
            fresh = self.command is not None and self.policy.command_fresh(
                time.monotonic(), self.command[0])
            x2d = self.command[1] if fresh and self.command else np.zeros(self.m)
            self.u_ref = (x2d - self.plant.velocity) / self.dt
        # The scenario's disturbance, on the node's clock (as the simulation applies it).
        w = (self.disturbance(self.ticks * self.period) if self.disturbance is not None
             else None)
        self.plant.step(self.u_ref, self.period, w)
        self.ticks += 1
        stamp = self.rospy.Time.now()
        world, body = self.uav.world_frame, self.uav.body_frame
        p = self.frame.to_world(self.plant.position)
        v_world = self.frame.rotation[:, : self.m] @ self.plant.velocity
        qx, qy, qz, qw = self.orientation
        if self.odom is not None:  # REP 105: the twist in the body frame (child_frame_id)
            odom = Odometry()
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
            pose = PoseStamped()
            pose.header.stamp = stamp
            pose.header.frame_id = world
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
            q = pose.pose.orientation
            q.x, q.y, q.z, q.w = qx, qy, qz, qw
            self.pose.publish(pose)
            velocity = TwistStamped()
            velocity.header = pose.header
            velocity.twist.linear.x, velocity.twist.linear.y, velocity.twist.linear.z = v_world
            self.velocity.publish(velocity)
        transform = TransformStamped()
        transform.header.stamp = stamp
        transform.header.frame_id = world
        transform.child_frame_id = body
        translation = transform.transform.translation
        translation.x, translation.y, translation.z = p
        rotation = transform.transform.rotation
        rotation.x, rotation.y, rotation.z, rotation.w = qx, qy, qz, qw
        self.tf.sendTransform(transform)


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
    """

    def __init__(self, scenario: Scenario, topics: Topics = Topics(),
                 axis_map: AxisMap = AxisMap(), home: Sequence[float] = (0.0, 0.0, 0.0),
                 rate_hz: float = 200.0, device: DevicePreset = DEVICES["generic"]) -> None:
        rospy = import_rospy()
        from geometry_msgs.msg import PoseStamped

        self.rospy = rospy
        self.m = scenario.dim
        profile: DeviceProfile = replace(scenario.device, servo_rate_hz=rate_hz)
        self.operator = SimulatedOperator(scenario.operator, scenario.plan, profile)
        self.W = axis_map.matrix(self.m)
        self.home = np.asarray(home, dtype=float)
        self.felt = np.zeros(self.m)
        self._pose_type = PoseStamped
        self.device_preset = device
        rospy.Subscriber(topics.force, device.message_type(), self._on_force, queue_size=1,
                         tcp_nodelay=True)
        self.pose = rospy.Publisher(topics.pose, PoseStamped, queue_size=1, tcp_nodelay=True)
        self.timer = rospy.Timer(rospy.Duration.from_sec(1.0 / rate_hz), self._tick)

    def _on_force(self, msg: Any) -> None:
        self.felt = self.W @ self.device_preset.read_force(msg)

    def _tick(self, _event: Any) -> None:
        d = self.operator.step(self.felt)
        pose = self._pose_type()
        pose.header.stamp = self.rospy.Time.now()
        pose.header.frame_id = "device"
        position = (self.home + self.W.T @ d) / self.device_preset.scale
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = position
        pose.pose.orientation.w = 1.0
        self.pose.publish(pose)


def run_node(kind: str, scenario: Scenario, condition: Condition | None = None,
             **options: Any) -> None:
    """Start node ``kind`` (``generator``, ``uav`` or ``operator``) and spin until shutdown.

    Parameters
    ----------
    kind : str
        Which node.
    scenario : Scenario
        The experiment.
    condition : Condition, optional
        The force law (generator only).
    **options : Any
        Passed to the node's constructor.
    """
    rospy = import_rospy()
    wait_for_master()
    rospy.init_node(f"safeteleop_{kind}", anonymous=False)
    # ROS private parameters override the presets (e.g. _pose_topic:=/my/pose,
    # _scale:=0.001, _axis_map:=+x,+y,+z, _setpoint_rate_hz:=30, _frame_yaw_deg:=90).
    device = options.get("device", DEVICES["generic"])
    uav = options.get("uav", UAVS["generic"])
    if rospy.has_param("~setpoint_rate_hz"):
        uav = replace(uav, setpoint_rate_hz=float(rospy.get_param("~setpoint_rate_hz")))
    options["uav"] = uav
    topics = options.get("topics", Topics.for_presets(device, uav))
    overrides = {name: rospy.get_param(f"~{name}_topic", getattr(topics, name))
                 for name in ("pose", "force", "odom", "cmd_vel", "state", "uav_pose",
                              "velocity")}
    options["topics"] = Topics(**overrides)
    options["device"], options["axis_map"], home = _device_parameters(
        rospy, device, options.get("axis_map"))
    origin = _numbers(rospy.get_param("~frame_origin", "0,0,0"), "_frame_origin")
    yaw = math.radians(float(rospy.get_param("~frame_yaw_deg", 0.0)))
    frame = ScenarioFrame(tuple(origin), yaw)
    if kind in ("generator", "uav"):
        options["frame"] = frame
    else:
        options.pop("uav", None)
    if kind == "uav":
        for name in ("axis_map", "home", "device"):
            options.pop(name, None)
        options["heading"] = math.radians(float(rospy.get_param("~heading_deg", 0.0)))
    if kind == "generator":
        assert condition is not None
        if home is not None:  # _home:=x,y,z (device frame, m) fixes the centre
            options["home"] = home
        if rospy.has_param("~servo_rate_hz"):
            options["servo_rate_hz"] = float(rospy.get_param("~servo_rate_hz"))
        GeneratorNode(scenario, condition, **options)
    elif kind == "uav":
        UavNode(scenario, **options)
    elif kind == "operator":
        OperatorNode(scenario, **options)
    else:
        raise ValueError(f"node must be generator, uav or operator, got {kind!r}")
    rospy.spin()


def _device_parameters(rospy: Any, device: DevicePreset, axis_map: AxisMap | None,
                       ) -> tuple[DevicePreset, AxisMap, list[float] | None]:
    """Return the device preset, axes and home with the node's private parameters applied.

    ``_scale`` (metres per pose unit), ``_axis_map:=+x,+y,+z`` and ``_home:=x,y,z``
    (device frame, m; None: the first pose), for the nodes and ``fly --input ros``.
    """
    spec = ",".join((axis_map or AxisMap(device.axis_map)).spec)
    axes = AxisMap(tuple(str(rospy.get_param("~axis_map", spec)).split(",")))
    scale = float(rospy.get_param("~scale", device.scale))
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"_scale must be a finite number > 0, got {scale!r}")
    home = (_numbers(rospy.get_param("~home"), "_home") if rospy.has_param("~home")
            else None)
    return replace(device, scale=scale), axes, home


def _numbers(value: Any, name: str) -> list[float]:
    """Parse a parameter given as ``x,y,z`` (a string) or a YAML list."""
    items = value.split(",") if isinstance(value, str) else value
    try:
        return [float(item) for item in items]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers separated by commas, got {value!r}") from None


def feed_live_session(session: LiveSession, device: DevicePreset = DEVICES["generic"],
                      axis_map: AxisMap | None = None) -> None:
    """Feed a live session (``safeteleop fly --input ros``) from a haptic device over ROS.

    The stylus pose (the preset's pose topic, in its unit, from its home: the first pose
    unless ``_home`` fixes it) becomes the session's input, and every servo tick of the
    session's device output (limited, ramped, zero in the safe state) is published as the
    preset's force message, both through the preset's axis map. The private parameters
    of the generator node apply (``_pose_topic``, ``_force_topic``, ``_axis_map``,
    ``_scale``, ``_home``), and so do the omni buttons (grey re-arms, white clutches).

    Parameters
    ----------
    session : LiveSession
        The session to feed (its input channel and device output).
    device : DevicePreset
        The driver (:data:`~safeteleop.apps.ros_devices.DEVICES`).
    axis_map : AxisMap, optional
        Device ↔ world axes (default: the preset's, or ``_axis_map``).
    """
    rospy = import_rospy()
    from geometry_msgs.msg import PoseStamped

    wait_for_master()
    rospy.init_node("safeteleop_fly", anonymous=True, disable_signals=True)
    device, axes, home = _device_parameters(rospy, device, axis_map)
    topics = Topics.for_presets(device)
    W = axes.matrix(session.dim)
    stylus = Stylus(device, home, lambda message: rospy.loginfo("safeteleop fly: %s",
                                                                message))

    def on_pose(msg: Any) -> None:
        d = stylus.pose(msg)
        session.input.update(np.zeros(session.dim) if stylus.clutched else W @ d, "ros")

    def on_button(msg: Any) -> None:
        if stylus.button(msg):
            session.request(arm=True)

    rospy.Subscriber(rospy.get_param("~pose_topic", topics.pose), PoseStamped, on_pose,
                     queue_size=1, tcp_nodelay=True)
    if device.button_topic is not None:
        rospy.Subscriber(device.button_topic, message_class("omni_msgs/OmniButtonEvent"),
                         on_button, queue_size=10)
    publisher = rospy.Publisher(rospy.get_param("~force_topic", topics.force),
                                device.message_type(), queue_size=1, tcp_nodelay=True)
    ticked = threading.Event()
    session.on_servo = lambda _force: ticked.set()  # the loop only signals; this publishes

    def feed() -> None:
        while not session.stop_event.is_set():
            if ticked.wait(timeout=0.1):
                ticked.clear()
                publisher.publish(device.force_message(W.T @ session.output.force_n,
                                                       stylus.raw_position))

    threading.Thread(target=feed, daemon=True).start()


def launch(scenario: str, method: str, k: float, E_max: float, energy_rate: str,
           device: str = "generic", uav: str = "generic", authority: str = "operator") -> int:
    """Run ``roslaunch safeteleop teleop.launch`` (the three nodes) and wait for it.

    Parameters
    ----------
    scenario : str
        Scenario name or file.
    method : str
        Force law of the generator.
    k, E_max : float
        Its parameters.
    energy_rate : str
        ``paper`` or ``sampled``.
    device : str
        The device preset the generator and the stand-in operator speak.
    uav : str
        The UAV preset the generator and the stand-in UAV speak.
    authority : str
        Who flies the UAV: ``operator`` (the paper) or ``shared`` (the generator sends
        the CBF-filtered command).

    Returns
    -------
    int
        roslaunch's exit status.
    """
    import os
    import shutil
    import subprocess
    import tempfile
    from importlib import resources

    source = resources.files("safeteleop.apps") / "ros_package"
    with tempfile.TemporaryDirectory() as root:
        package = os.path.join(root, "safeteleop")
        shutil.copytree(str(source), package)
        os.chmod(os.path.join(package, "scripts", "safeteleop_node"), 0o755)
        env = dict(os.environ, SAFETELEOP_PYTHON=sys.executable,
                   ROS_PACKAGE_PATH=os.pathsep.join(
                       [root, os.environ.get("ROS_PACKAGE_PATH", "")]).strip(os.pathsep))
        command = ["roslaunch", "safeteleop", "teleop.launch", f"scenario:={scenario}",
                   f"method:={method}", f"k:={k}", f"E_max:={E_max}",
                   f"energy_rate:={energy_rate}", f"device:={device}", f"uav:={uav}",
                   f"authority:={authority}"]
        return _supervise(subprocess.Popen(command, env=env, start_new_session=True))


def _supervise(process: Any, grace_s: float = 20.0) -> int:
    """Wait for roslaunch; on SIGINT or SIGTERM stop it and every node it started.

    roslaunch runs in its own session (its nodes in its process group), so a signal to
    the launcher alone reaches it only through here: it is given SIGINT (its own clean
    shutdown of the nodes), and the launcher returns only once no process of the group
    is left, escalating to SIGTERM and SIGKILL after ``grace_s`` each.

    Returns
    -------
    int
        roslaunch's exit status, or 128 plus the signal that stopped the launcher.
    """
    import os
    import signal

    received: list[int] = []

    def forward(signum: int, _frame: object) -> None:
        received.append(signum)
        if process.poll() is None:
            process.send_signal(signal.SIGINT)

    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = process.wait()
    finally:
        for escalation in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if _group_gone(process.pid, grace_s):
                break
            try:
                os.killpg(process.pid, escalation)
            except ProcessLookupError:
                break
        process.wait()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return 128 + received[0] if received else code


def _group_gone(group: int, timeout_s: float) -> bool:
    """Return whether no process of ``group`` is left, waiting up to ``timeout_s``."""
    import os

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return True
        except PermissionError:  # pragma: no cover - a group we may not signal
            return False
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.1)
