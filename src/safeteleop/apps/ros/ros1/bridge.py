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

Devices: ``device`` (:data:`~safeteleop.apps.ros.devices.DEVICES`) sets the driver's pose
and force topics, its force message type (``WrenchStamped``, ``omni_msgs/OmniFeedback``,
``geomagic_control/DeviceFeedback``), its pose unit and axes, and its buttons (omni: grey
re-arms, white clutches); private parameters override each (``_axis_map``, ``_scale``).

UAVs: ``uav`` (:data:`~safeteleop.apps.ros.uavs.UAVS`) sets the setpoint topic, type,
frame and rate (MAVROS: ``TwistStamped`` in ENU, streamed; hector: ``Twist`` in the yaw
frame) and the state topics (odometry, or MAVROS's pose + ``velocity_local``);
:class:`~safeteleop.apps.ros.uavs.ScenarioFrame` (``_frame_origin``, ``_frame_yaw_deg``)
places the scenario in the UAV's world frame. A preset that refuses stale state (MAVROS)
gets no setpoint while the state is stale, so the autopilot's own failsafe acts.

Axes: ``axis_map`` gives, for each world axis, the device axis and sign it comes from
(default ``("+x", "-z", "+y")``: the Touch's x is world x, pushing the stylus away from
you (−z) flies forward (+y), up is up). Forces are mapped back with the inverse.

ROS 1 comes from Debian (``apt-get install ros-core python3-rospy python3-geometry-msgs
python3-nav-msgs python3-tf2-ros``); its Python packages live in
``/usr/lib/python3/dist-packages``, which is appended to ``sys.path`` when needed.

The nodes themselves are :mod:`safeteleop.apps.ros.nodes` (one core for both ROS versions);
this module is their ROS 1 transport (:class:`Ros1Transport`: rospy publishers,
subscribers, timers, private parameters), the master check and ``roslaunch``. The same
nodes run on ROS 2 over DDS: :mod:`safeteleop.apps.ros.ros2.bridge`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from safeteleop.apps.ros.devices import DEVICES, DevicePreset
from safeteleop.apps.ros.launch import defer_stops, supervise
from safeteleop.apps.ros.nodes import GeneratorNode, start_node
from safeteleop.apps.ros.output_stage import AxisMap, Stylus, servo_ticks, setpoint_ticks
from safeteleop.apps.ros.output_stage import feed_live_session as feed_session
from safeteleop.apps.ros.ros1.env import import_rospy
from safeteleop.apps.ros.ros1.messages import DRIVER_TYPES, message_class
from safeteleop.apps.ros.stand_ins import OperatorNode, UavNode
from safeteleop.apps.ros.transport import Publisher, Topics
from safeteleop.apps.ros.watchdogs import FAULT_BITS, FAULT_NONE, NOT_ARMED, STATE_FIELDS, WAITING
from safeteleop.config.laws import Condition
from safeteleop.config.scenario import Scenario

if TYPE_CHECKING:
    from safeteleop.apps.live.session import LiveSession

__all__ = [
    "FAULT_BITS",
    "FAULT_NONE",
    "NOT_ARMED",
    "STATE_FIELDS",
    "WAITING",
    "AxisMap",
    "GeneratorNode",
    "OperatorNode",
    "Ros1Transport",
    "Stylus",
    "Topics",
    "UavNode",
    "feed_live_session",
    "import_rospy",
    "launch",
    "ros1_class",
    "run_node",
    "servo_ticks",
    "setpoint_ticks",
    "wait_for_master",
]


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
            answer: Any = xmlrpc.client.ServerProxy(uri, transport=Bounded()).getPid("/safeteleop")
            if isinstance(answer, list | tuple) and answer and answer[0] == 1:
                return uri
            reason = f"getPid answered {answer!r}"
        except (OSError, xmlrpc.client.Error, ValueError) as error:
            reason = str(error) or type(error).__name__
        if time.monotonic() >= deadline:
            raise ConnectionError(
                f"no ROS master answered at {uri} within {timeout_s:g} s "
                f"({reason}); start roscore or set ROS_MASTER_URI"
            )
        time.sleep(0.25)


def ros1_class(type_name: str) -> Any:
    """Return the rospy message class of ``type_name`` (``package/Name``).

    The standard types come from their Debian packages, the drivers' own
    (:data:`~safeteleop.apps.ros.ros1.messages.DRIVER_TYPES`) are generated by genpy.

    Raises
    ------
    ValueError
        If ``type_name`` is not ``package/Name``.
    """
    import importlib

    import_rospy()
    if type_name in DRIVER_TYPES:
        return message_class(type_name)
    package, _, name = type_name.partition("/")
    if not package or not name or "/" in name:
        raise ValueError(f"type_name must be 'package/Name', got {type_name!r}")
    return getattr(importlib.import_module(f"{package}.msg"), name)


#: ROS 1 queue sizes of the bridge's topic profiles (:mod:`safeteleop.apps.ros.nodes`).
QUEUE_SIZES = {
    "stream": 1,
    "sensor_data": 1,
    "record": 100,
    "diagnostics": 10,
    "latest": 1,
    "events": 10,
}


class Ros1Transport:
    """The bridge core's transport over rospy (a node already initialised).

    Parameters are the node's private ones (``_scale:=0.001`` on the command line is
    ``~scale``); latest-value topics use ``tcp_nodelay`` and a queue of one.
    """

    label = "ROS 1"

    def __init__(self) -> None:
        self.rospy = import_rospy()
        self._tf: Any = None

    def message(self, type_name: str) -> Any:
        """Return a new rospy message of ``type_name``."""
        return ros1_class(type_name)()

    def stamp(self) -> Any:
        """Return ``rospy.Time.now()``."""
        return self.rospy.Time.now()

    def subscribe(
        self, topic: str, type_name: str, callback: Callable[[Any], None], profile: str = "latest"
    ) -> None:
        """Subscribe ``callback`` to ``topic``."""
        self.rospy.Subscriber(
            topic,
            ros1_class(type_name),
            callback,
            queue_size=QUEUE_SIZES[profile],
            tcp_nodelay=profile == "latest",
        )

    def publisher(self, topic: str, type_name: str, profile: str = "stream") -> Publisher:
        """Return a ``rospy.Publisher``."""
        publisher: Publisher = self.rospy.Publisher(
            topic,
            ros1_class(type_name),
            queue_size=QUEUE_SIZES[profile],
            tcp_nodelay=profile in ("stream", "sensor_data"),
        )
        return publisher

    def send_transform(self, transform: Any) -> None:
        """Broadcast through ``tf2_ros.TransformBroadcaster``."""
        if self._tf is None:
            import tf2_ros

            self._tf = tf2_ros.TransformBroadcaster()
        self._tf.sendTransform(transform)

    def timer(self, period: float, callback: Callable[[], None]) -> None:
        """Start a ``rospy.Timer`` (a publish that meets the shutdown ends it quietly)."""

        def tick(_event: Any) -> None:
            try:
                callback()
            except self.rospy.exceptions.ROSException:
                # rospy closes the topics as it shuts down, between a tick's check and its
                # publish: then the tick just ends; at any other time it is a real error.
                if self.running():
                    raise

        self.rospy.Timer(self.rospy.Duration.from_sec(period), tick)

    def running(self) -> bool:
        """Return whether no shutdown was requested.

        rospy closes its topics before ``is_shutdown()`` turns true;
        ``is_shutdown_requested()`` is the earlier sign.
        """
        return not self.rospy.core.is_shutdown_requested()

    def info(self, text: str) -> None:
        """``rospy.loginfo``."""
        self.rospy.loginfo("%s", text)

    def warn(self, text: str) -> None:
        """``rospy.logwarn``."""
        self.rospy.logwarn("%s", text)

    def has_param(self, name: str) -> bool:
        """Return whether the private parameter ``~name`` is set."""
        return bool(self.rospy.has_param(f"~{name}"))

    def param(self, name: str, default: Any = None) -> Any:
        """Return the private parameter ``~name``."""
        return self.rospy.get_param(f"~{name}", default)


def run_node(
    kind: str, scenario: Scenario, condition: Condition | None = None, **options: Any
) -> None:
    """Start ROS 1 node ``kind`` (``generator``, ``uav`` or ``operator``) and spin.

    Parameters
    ----------
    kind : str
        Which node.
    scenario : Scenario
        The experiment.
    condition : Condition, optional
        The force law (generator only).
    **options : Any
        Passed to the node's constructor; private parameters override the presets
        (``_pose_topic:=/my/pose``, ``_scale:=0.001``, ``_axis_map:=+x,+y,+z``,
        ``_setpoint_rate_hz:=30``, ``_frame_yaw_deg:=90``; see
        :func:`~safeteleop.apps.ros.nodes.start_node`).
    """
    rospy = import_rospy()
    wait_for_master()
    try:
        rospy.init_node(f"safeteleop_{kind}", anonymous=False)
    except rospy.exceptions.ROSInitException:
        if rospy.is_shutdown():  # stopped while it registered: rospy's own words for it
            raise KeyboardInterrupt from None
        raise
    start_node(kind, scenario, condition, Ros1Transport(), **options)
    rospy.spin()


def feed_live_session(
    session: LiveSession, device: DevicePreset = DEVICES["generic"], axis_map: AxisMap | None = None
) -> None:
    """Feed a live session (``safeteleop fly --input ros``) from a haptic device over ROS 1.

    See :func:`safeteleop.apps.ros.output_stage.feed_live_session`; the private parameters of the
    generator node apply (``_pose_topic``, ``_force_topic``, ``_axis_map``, ``_scale``,
    ``_home``).

    Parameters
    ----------
    session : LiveSession
        The session to feed (its input channel and device output).
    device : DevicePreset
        The driver (:data:`~safeteleop.apps.ros.devices.DEVICES`).
    axis_map : AxisMap, optional
        Device ↔ world axes (default: the preset's, or ``_axis_map``).
    """
    rospy = import_rospy()
    wait_for_master()
    rospy.init_node("safeteleop_fly", anonymous=True, disable_signals=True)
    feed_session(session, Ros1Transport(), device, axis_map)


def launch(
    scenario: str, law: Sequence[str] = (), device: str = "generic", uav: str = "generic"
) -> int:
    """Run ``roslaunch safeteleop teleop.launch`` (the three nodes) and wait for it.

    Parameters
    ----------
    scenario : str
        Scenario name or file.
    law : sequence of str
        The generator's force-law flags (``--method l2 --k 0.5 --authority shared``; those
        not given keep the law's defaults).
    device : str
        The device preset the generator and the stand-in operator speak.
    uav : str
        The UAV preset the generator and the stand-in UAV speak.

    Returns
    -------
    int
        roslaunch's exit status.
    """
    import os
    import shutil
    import tempfile
    from importlib import resources

    source = resources.files("safeteleop.apps.ros.ros1") / "ros_package"
    with tempfile.TemporaryDirectory() as root:
        package = os.path.join(root, "safeteleop")
        shutil.copytree(str(source), package)
        os.chmod(os.path.join(package, "scripts", "safeteleop_node"), 0o755)
        env = dict(
            os.environ,
            SAFETELEOP_PYTHON=sys.executable,
            ROS_PACKAGE_PATH=os.pathsep.join([root, os.environ.get("ROS_PACKAGE_PATH", "")]).strip(
                os.pathsep
            ),
        )
        command = [
            *_roslaunch_interpreter(),
            "-c",
            QUIET_ROSLAUNCH,
            "safeteleop",
            "teleop.launch",
            f"scenario:={scenario}",
            f"law:={' '.join(law)}",
            f"device:={device}",
            f"uav:={uav}",
        ]
        return supervise(lambda spawn: [spawn(command, env=env, preexec_fn=defer_stops)])


#: roslaunch's own ``main``, run so that a stop during its start says nothing more.
#: roslaunch catches Ctrl-C only once it spins: one during its start (reading the launch
#: file, starting the nodes, which it stops itself on the way out) ends in a bare
#: ``KeyboardInterrupt`` traceback. Here it ends with 130, as a stop while it spins does;
#: SIGTERM is taken as SIGINT (roslaunch stops its nodes on either). The safeteleop nodes
#: it starts begin with SIGINT and SIGTERM blocked (as ``launch.defer_stops`` does for
#: ROS 2): roslaunch's SIGINT to a node whose interpreter is still starting waits until
#: the node's own handlers take it, and a node started by roslaunch's main thread is sent
#: SIGTERM if roslaunch dies. roslaunch itself starts with the stops blocked too
#: (``launch.defer_stops``), unblocked once its SIGTERM handler is in.
QUIET_ROSLAUNCH = """\
import ctypes, os, signal, subprocess, sys, threading, types
def stop(signum, frame):
    raise KeyboardInterrupt
signal.signal(signal.SIGTERM, stop)
try:
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    import roslaunch
    import roslaunch.nodeprocess
    def popen(args, *more, preexec_fn=None, **options):
        if args and os.path.basename(args[0]) == "safeteleop_node":
            main = threading.current_thread() is threading.main_thread()
            def preexec_fn(inner=preexec_fn):
                if inner is not None:
                    inner()
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
                if main:  # SIGTERM when roslaunch dies (the forking thread is its main)
                    ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)
        return subprocess.Popen(args, *more, preexec_fn=preexec_fn, **options)
    roslaunch.nodeprocess.subprocess = types.SimpleNamespace(
        Popen=popen, PIPE=subprocess.PIPE, call=subprocess.call
    )
    roslaunch.main(["roslaunch", *sys.argv[1:]])
except KeyboardInterrupt:
    sys.exit(130)
"""


def _roslaunch_interpreter() -> list[str]:
    """Return the interpreter of the ``roslaunch`` on PATH, from its ``#!`` line.

    roslaunch is the ROS installation's Python program (here Debian's ``/usr/bin/python3``,
    not this package's), so its own interpreter runs it.
    """
    import shutil

    script = shutil.which("roslaunch")
    if script is None:
        raise OSError("roslaunch is not on PATH: install ROS 1 (ros-core) or source its setup")
    with open(script, "rb") as file:
        first = file.readline().decode(errors="replace").strip()
    if not first.startswith("#!"):
        raise OSError(f"{script} is not a Python script (no #! line): cannot run roslaunch")
    return first[2:].split()
