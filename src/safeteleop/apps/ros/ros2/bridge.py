"""ROS 2 bridge: the same three nodes over DDS, as a ROS 2 system sees ordinary ROS 2 nodes.

``safeteleop ros2 generator|uav|operator|launch`` runs the nodes of
:mod:`safeteleop.apps.ros.ros1.bridge` (the same :class:`~safeteleop.loop.station.Station`,
watchdogs, device output stage, presets and parameters: one core,
:mod:`safeteleop.apps.ros.nodes`) over Cyclone DDS (the ``cyclonedds`` Python bindings, the
``[ros2]`` extra), with ROS 2's conventions on the wire:

- topic ``/phantom/pose`` is the DDS topic ``rt/phantom/pose``; type
  ``geometry_msgs/msg/PoseStamped`` is the DDS type
  ``geometry_msgs::msg::dds_::PoseStamped_`` with its ROS 2 fields, in CDR (XCDR1)
  (:mod:`safeteleop.apps.ros.ros2.messages`);
- QoS: publishers use ROS 2's default profile (reliable, volatile, keep-last 10; ``/tf``
  keep-last 100 as tf2's broadcaster) — a UAV stand-in playing MAVROS publishes its state
  with the sensor-data profile (best effort, keep-last 5) as MAVROS 2 does; the inputs a
  loop samples (stylus pose, odometry, setpoints) are read best effort, keep-last 1, which
  matches a reliable and a best-effort writer alike; buttons and re-arm requests are read
  reliably;
- ``ROS_DOMAIN_ID`` (default 0) picks the domain; ``ROS_LOCALHOST_ONLY=1`` (Humble) or
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (Jazzy) keeps discovery on this machine.
  A ``CYCLONEDDS_URI`` the user sets is Cyclone's own configuration and wins;
- parameters as ROS 2 gives them: ``--ros-args -p scale:=0.001 -p axis_map:=+x,+y,+z``
  (the names of :func:`~safeteleop.apps.ros.nodes.start_node`), and topic remapping
  ``-r /phantom/pose:=/my/pose``;
- logs in rcutils' console format on stderr (``[INFO] [time] [node]: message``).

What a ROS 2 system does not see: these processes are not rcl nodes, so ``ros2 node list``
does not list them (it reads ``ros_discovery_info``, which only rmw publishes); their
topics are listed and echoed (``ros2 topic list``, ``ros2 topic echo
/phantom/force_feedback``), and they have no parameter services or ``/rosout``.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from safeteleop.apps.ros.devices import DEVICES, DevicePreset
from safeteleop.apps.ros.launch import Spawn, defer_stops, supervise
from safeteleop.apps.ros.nodes import NODES, start_node
from safeteleop.apps.ros.output_stage import feed_live_session as feed_session
from safeteleop.apps.ros.transport import Publisher
from safeteleop.config.laws import Condition
from safeteleop.config.scenario import Scenario

if TYPE_CHECKING:
    from safeteleop.apps.live.session import LiveSession
    from safeteleop.apps.ros.output_stage import AxisMap

#: The domains a ``ROS_DOMAIN_ID`` may name (DDS's port mapping allows 0–232).
MAX_DOMAIN_ID = 232
#: How each profile of the bridge core is a DDS QoS: (reliable, depth, transient local).
#: ``px4_out`` is how PX4's bridge publishes ``/fmu/out``: best effort, transient local.
PROFILES = {
    "stream": (True, 10, False),
    "record": (True, 10, False),
    "diagnostics": (True, 10, False),
    "sensor_data": (False, 5, False),
    "px4_out": (False, 1, True),
    "tf": (True, 100, False),
    "latest": (False, 1, False),
    "events": (True, 10, False),
}
#: How long a reliable writer may block when the readers' queues are full, s (ROS 2: 0.1).
MAX_BLOCKING_S = 0.1


def ros2_name(type_name: str) -> str:
    """Return the ROS 2 name of a type written the ROS 1 way: ``pkg/Name`` → ``pkg/msg/Name``.

    Raises
    ------
    ValueError
        If ``type_name`` is not ``package/Name``.
    """
    package, _, name = type_name.partition("/")
    if not package or not name or "/" in name:
        raise ValueError(f"type_name must be 'package/Name', got {type_name!r}")
    return f"{package}/msg/{name}"


def domain_id(environ: Any = os.environ) -> int:
    """Return ``ROS_DOMAIN_ID`` as ROS 2 reads it (unset or empty: 0).

    Raises
    ------
    ValueError
        If it is not a whole number in [0, 232].
    """
    text = environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    if not text.isdigit() or int(text) > MAX_DOMAIN_ID:
        raise ValueError(
            f"ROS_DOMAIN_ID must be a whole number in [0, {MAX_DOMAIN_ID}], got {text!r}"
        )
    return int(text)


def localhost_only(environ: Any = os.environ) -> bool:
    """Return whether discovery stays on this machine (Humble's or Jazzy's variable)."""
    return (
        environ.get("ROS_LOCALHOST_ONLY", "").strip() == "1"
        or environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").strip().upper() == "LOCALHOST"
    )


#: Cyclone's configuration for localhost-only discovery (the loopback, multicast on it).
LOCALHOST_CONFIG = (
    '<CycloneDDS><Domain Id="any"><General><Interfaces>'
    '<NetworkInterface address="127.0.0.1" multicast="true"/>'
    "</Interfaces></General></Domain></CycloneDDS>"
)


def parse_ros_args(arguments: Sequence[str]) -> tuple[dict[str, Any], dict[str, str]]:
    """Return the parameters and remappings of ROS 2 arguments (after ``--ros-args``).

    ``-p name:=value`` (also ``--param``) sets a parameter; its value is read as ROS 2
    reads YAML scalars: ``true``/``false``, a whole number, a decimal number, a list
    ``[1, 2, 3]``, or else a string (quotes removed). ``-r from:=to`` (``--remap``)
    renames a topic. A ``--`` ends the ROS arguments.

    Parameters
    ----------
    arguments : sequence of str
        What followed ``--ros-args``.

    Returns
    -------
    tuple of dict
        ``(parameters, remappings)``.

    Raises
    ------
    ValueError
        For an argument that is not ``-p``/``-r`` with ``name:=value``.
    """
    parameters: dict[str, Any] = {}
    remaps: dict[str, str] = {}
    items = list(arguments)
    i = 0
    while i < len(items):
        flag = items[i]
        if flag == "--":
            break
        if flag not in ("-p", "--param", "-r", "--remap") or i + 1 >= len(items):
            raise ValueError(
                f"ros-args must be '-p name:=value' or '-r from:=to', got "
                f"{' '.join(items[i : i + 2])!r}"
            )
        name, sep, value = items[i + 1].partition(":=")
        if not sep or not name:
            raise ValueError(f"ros-args {flag} needs name:=value, got {items[i + 1]!r}")
        if flag in ("-p", "--param"):
            parameters[name] = parse_value(value)
        else:
            remaps[name] = value
        i += 2
    return parameters, remaps


def parse_value(text: str) -> Any:
    """Return a parameter value as ROS 2 reads a YAML scalar or flat list (never evaluated)."""
    stripped = text.strip()
    if stripped.startswith("[") and stripped.endswith("]"):
        inner = stripped[1:-1].strip()
        return [parse_value(item) for item in inner.split(",")] if inner else []
    if stripped.lower() in ("true", "false"):
        return stripped.lower() == "true"
    for kind in (int, float):
        try:
            return kind(stripped)
        except ValueError:
            pass
    if len(stripped) >= 2 and stripped[0] == stripped[-1] and stripped[0] in "'\"":
        return stripped[1:-1]
    return stripped


class Ros2Transport:
    """The bridge core's transport over Cyclone DDS with ROS 2's names and QoS.

    Parameters
    ----------
    name : str
        The node's name (in its log lines).
    parameters : dict, optional
        The node's parameters (``-p``), by name.
    remaps : dict, optional
        Topic remappings (``-r``), ROS name to ROS name.
    environ : mapping, optional
        Where ``ROS_DOMAIN_ID`` and the localhost variables are read (default the
        process environment).

    Raises
    ------
    ImportError
        When ``cyclonedds`` is not installed (the ``[ros2]`` extra).
    ValueError
        For a bad ``ROS_DOMAIN_ID``.
    """

    label = "ROS 2"

    def __init__(
        self,
        name: str,
        parameters: dict[str, Any] | None = None,
        remaps: dict[str, str] | None = None,
        environ: Any = os.environ,
    ) -> None:
        from cyclonedds.domain import Domain, DomainParticipant

        from safeteleop.apps.ros.ros2 import messages as ros2_messages

        self.name = name
        self.parameters = dict(parameters or {})
        self.remaps = dict(remaps or {})
        self.domain_id = domain_id(environ)
        self._types = ros2_messages.TYPES
        self._messages = ros2_messages
        # Localhost only: Cyclone's domain configured before the participant joins it.
        self._domain = (
            Domain(self.domain_id, LOCALHOST_CONFIG)
            if localhost_only(environ) and not environ.get("CYCLONEDDS_URI")
            else None
        )
        self.participant = DomainParticipant(self.domain_id)
        from cyclonedds.core import GuardCondition, WaitSet

        self._waitset = WaitSet(self.participant)
        self._wake = GuardCondition(self.participant)  # wakes the wait: a reader, or the end
        self._waitset.attach(self._wake)
        self._readers: list[tuple[str, Any, Any, Callable[[Any], None], bool]] = []
        self._dispatcher: threading.Thread | None = None
        self._topics: dict[str, Any] = {}
        self._entities: list[Any] = []  # readers and writers, kept alive
        self._tf: Publisher | None = None
        self.stopped = threading.Event()
        self._failed = False
        self._lock = threading.Lock()

    def _qos(self, profile: str) -> Any:
        from cyclonedds.core import Policy, Qos
        from cyclonedds.util import duration

        reliable, depth, transient = PROFILES[profile]
        reliability = (
            Policy.Reliability.Reliable(duration(seconds=MAX_BLOCKING_S))
            if reliable
            else Policy.Reliability.BestEffort
        )
        return Qos(
            reliability,
            Policy.Durability.TransientLocal if transient else Policy.Durability.Volatile,
            Policy.History.KeepLast(depth),
            Policy.DataRepresentation(use_cdrv0_representation=True),
        )

    def _topic(self, topic: str, type_name: str) -> Any:
        from cyclonedds.topic import Topic

        from safeteleop.apps.ros.ros2.messages import dds_topic_name

        topic = self.remaps.get(topic, topic)
        with self._lock:
            if topic not in self._topics:
                self._topics[topic] = Topic(
                    self.participant, dds_topic_name(topic), self.kind(type_name)
                )
            return self._topics[topic]

    def kind(self, type_name: str) -> Any:
        """Return the DDS type (an ``IdlStruct`` class) of ``type_name`` (``pkg/Name``).

        Raises
        ------
        ValueError
            If the bridge has no ROS 2 definition of that type.
        """
        full = ros2_name(type_name)
        if full not in self._types:
            raise ValueError(
                f"type_name must be one of the ROS 2 types of the bridge "
                f"({', '.join(sorted(self._types))}), got {type_name!r}"
            )
        return self._types[full]

    def message(self, type_name: str) -> Any:
        """Return a new message of ``type_name``."""
        return self.kind(type_name)()

    def stamp(self) -> Any:
        """Return the wall-clock time (ROS 2's default clock) as ``builtin_interfaces/Time``."""
        ns = time.time_ns()
        return self._messages.Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def subscribe(
        self, topic: str, type_name: str, callback: Callable[[Any], None], profile: str = "latest"
    ) -> None:
        """Call ``callback(message)`` for each sample on ``topic`` (``latest``: the newest).

        Callbacks run on one thread of the transport that waits on a DDS wait set (no
        callback from Cyclone's own threads into Python, whose lifetime ends unsafely).
        """
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState
        from cyclonedds.sub import DataReader

        kind = self.kind(type_name)
        reader = DataReader(self.participant, self._topic(topic, type_name), qos=self._qos(profile))
        condition = ReadCondition(reader, SampleState.Any | ViewState.Any | InstanceState.Any)
        with self._lock:
            self._entities += [reader, condition]
            self._readers.append((topic, reader, kind, callback, profile == "latest"))
            self._waitset.attach(condition)
            if self._dispatcher is None:
                self._dispatcher = threading.Thread(
                    target=self._dispatch, daemon=True, name=f"{self.name} subscriptions"
                )
                self._dispatcher.start()
        self._wake.set(True)  # the wait set has a new member

    def _dispatch(self) -> None:
        """Wait for samples on any subscription and hand them to their callbacks."""
        from cyclonedds.util import duration

        while not self.stopped.is_set():
            self._waitset.wait(duration(milliseconds=100))
            self._wake.set(False)
            with self._lock:
                readers = list(self._readers)
            for topic, reader, kind, callback, newest_only in readers:
                try:
                    samples = [s for s in reader.take(N=64) if isinstance(s, kind)]
                    for sample in samples[-1:] if newest_only else samples:
                        callback(sample)
                except Exception as error:  # a bug in a callback: stop loudly, not half-alive
                    self.error(f"callback of {topic} failed: {type(error).__name__}: {error}")
                    self._failed = True
                    self.stopped.set()
                    return

    def publisher(self, topic: str, type_name: str, profile: str = "stream") -> Publisher:
        """Return a DDS writer of ``type_name`` on ``topic`` (``publish`` writes)."""
        from cyclonedds.pub import DataWriter

        writer = DataWriter(self.participant, self._topic(topic, type_name), qos=self._qos(profile))
        self._entities.append(writer)
        return _Writer(writer)

    def send_transform(self, transform: Any) -> None:
        """Publish ``transform`` on ``/tf`` as a ``tf2_msgs/TFMessage`` (tf2's QoS)."""
        if self._tf is None:
            self._tf = self.publisher("/tf", "tf2_msgs/TFMessage", "tf")
        message = self.message("tf2_msgs/TFMessage")
        message.transforms = [transform]
        self._tf.publish(message)

    def timer(self, period: float, callback: Callable[[], None]) -> None:
        """Call ``callback()`` every ``period`` s on its own thread until shutdown."""

        def run() -> None:
            deadline = time.monotonic()
            while not self.stopped.is_set():
                try:
                    callback()
                except Exception as error:
                    self.error(f"timer failed: {type(error).__name__}: {error}")
                    self._failed = True
                    self.stopped.set()
                    return
                deadline += period
                late = time.monotonic() - deadline
                if late < 0:
                    self.stopped.wait(-late)
                elif late > period:  # behind: start again from now
                    deadline = time.monotonic()

        threading.Thread(target=run, name=f"{self.name} timer", daemon=True).start()

    def running(self) -> bool:
        """Return whether the node is up."""
        return not self.stopped.is_set()

    def _log(self, severity: str, text: str) -> None:
        print(
            f"[{severity}] [{time.time():.9f}] [{self.name}]: {text}", file=sys.stderr, flush=True
        )

    def info(self, text: str) -> None:
        """Log at info level (rcutils' format, stderr)."""
        self._log("INFO", text)

    def warn(self, text: str) -> None:
        """Log at warning level."""
        self._log("WARN", text)

    def error(self, text: str) -> None:
        """Log at error level."""
        self._log("ERROR", text)

    def has_param(self, name: str) -> bool:
        """Return whether ``-p name:=…`` was given."""
        return name in self.parameters

    def param(self, name: str, default: Any = None) -> Any:
        """Return the parameter ``name`` (``default`` when not given)."""
        return self.parameters.get(name, default)

    def spin(self) -> None:
        """Wait until shutdown: a failed callback (``failed`` is then set), or a signal.

        Raises
        ------
        KeyboardInterrupt
            Re-raised after the node stopped, when Ctrl-C or SIGTERM ended it.
        """
        try:
            while not self.stopped.wait(0.2):
                pass
        finally:
            self.close()

    def close(self) -> None:
        """Stop the node's threads; the servo thread's last (zero) force goes out first."""
        self.stopped.set()
        self._wake.set(True)
        time.sleep(0.05)
        if self._dispatcher is not None and self._dispatcher is not threading.current_thread():
            self._dispatcher.join(timeout=1.0)

    @property
    def failed(self) -> bool:
        """Whether a callback or a timer failed (and stopped the node)."""
        return self._failed


class _Writer:
    """``publish`` on a DDS writer."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer

    def publish(self, message: Any) -> None:
        """Write ``message``."""
        self.writer.write(message)


def transport_for(name: str, ros_args: Sequence[str] = ()) -> Ros2Transport:
    """Return the transport of node ``name`` with its ``--ros-args`` applied.

    Raises
    ------
    ValueError
        For bad ROS arguments or ``ROS_DOMAIN_ID``.
    """
    parameters, remaps = parse_ros_args(ros_args)
    return Ros2Transport(name, parameters, remaps)


def run_node(
    kind: str,
    scenario: Scenario,
    condition: Condition | None = None,
    ros_args: Sequence[str] = (),
    **options: Any,
) -> int:
    """Start ROS 2 node ``kind`` (``generator``, ``uav`` or ``operator``) and spin.

    Parameters
    ----------
    kind, scenario, condition, **options
        As for ROS 1's :func:`~safeteleop.apps.ros.ros1.bridge.run_node`.
    ros_args : sequence of str
        What followed ``--ros-args`` (``-p name:=value``, ``-r from:=to``).

    Returns
    -------
    int
        1 when a callback failed and stopped the node (its reason is logged).

    Raises
    ------
    KeyboardInterrupt
        When Ctrl-C or SIGTERM stopped the node.
    """
    transport = transport_for(f"safeteleop_{kind}", ros_args)
    start_node(kind, scenario, condition, transport, **options)
    transport.info(f"up on ROS 2 domain {transport.domain_id} (Cyclone DDS)")
    transport.spin()
    return 1 if transport.failed else 0


def feed_live_session(
    session: LiveSession,
    device: DevicePreset = DEVICES["generic"],
    axis_map: AxisMap | None = None,
    ros_args: Sequence[str] = (),
) -> None:
    """Feed a live session (``safeteleop fly --input ros2``) from a ROS 2 haptic device.

    See :func:`safeteleop.apps.ros.output_stage.feed_live_session`; the parameters are ROS 2's
    (``--ros-args -p pose_topic:=… -p scale:=…``).

    Parameters
    ----------
    session : LiveSession
        The session to feed.
    device : DevicePreset
        The driver.
    axis_map : AxisMap, optional
        Device ↔ world axes.
    ros_args : sequence of str
        What followed ``--ros-args``.
    """
    feed_session(session, transport_for("safeteleop_fly", ros_args), device, axis_map)


def launch(
    scenario: str,
    law: Sequence[str] = (),
    device: str = "generic",
    uav: str = "generic",
    ros_args: Sequence[str] = (),
) -> int:
    """Run the three ROS 2 nodes as processes, as ``ros launch`` does for ROS 1, and wait.

    The UAV and the generator are required (either ending stops the others); a signal to
    the launcher stops every node (SIGINT, then SIGTERM and SIGKILL after a grace time).

    Parameters
    ----------
    scenario : str
        Scenario name or file.
    law : sequence of str
        The generator's force-law flags (those not given keep the law's defaults).
    device, uav : str
        The presets.
    ros_args : sequence of str
        ROS arguments passed to every node.

    Returns
    -------
    int
        The first required node's exit status, or 128 plus the signal that stopped the
        launcher.
    """
    extra = ["--ros-args", *ros_args] if ros_args else []
    argv = {
        "uav": ["--uav", uav],
        "generator": [*law, "--device", device, "--uav", uav],
        "operator": ["--device", device],
    }

    def start(spawn: Spawn) -> list[Any]:
        started = {
            kind: spawn(
                [
                    sys.executable,
                    "-m",
                    "safeteleop",
                    "ros2",
                    kind,
                    "--scenario",
                    scenario,
                    *argv[kind],
                    *extra,
                ],
                preexec_fn=defer_stops,
            )
            for kind in NODES
        }
        return [started["uav"], started["generator"]]

    return supervise(start)
