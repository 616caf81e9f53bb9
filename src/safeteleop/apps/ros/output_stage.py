"""The device side of a node: the stylus in, the force out at the servo rate.

A driver's stylus becomes a displacement from its home (:class:`Stylus`: the clutch and
the buttons), through the device's axes (:class:`AxisMap`); the force goes back through
the device's own output stage (:class:`~safeteleop.loop.device.ForceOutput`: clamp, rate
limit, ramps), one message every servo tick (:func:`servo_ticks`; setpoints may stream
at the UAV stack's own rate, :func:`setpoint_ticks`). :func:`feed_live_session` does the
same for ``safeteleop fly --input ros`` and ``ros2``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from safeteleop.apps.ros.devices import DEVICES, DevicePreset
from safeteleop.apps.ros.transport import BUTTON_TYPE, Topics, Transport
from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    from safeteleop.apps.live.session import LiveSession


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


#: A servo loop this far behind (s) starts again from now instead of catching up.
CATCH_UP_S = 0.02


class ServoClock:
    """The pace of a servo loop: a tick every period, and a stall skipped, not caught up.

    Parameters
    ----------
    period : float
        The servo period, s.
    """

    def __init__(self, period: float) -> None:
        self.period = period
        #: Ticks run, and ticks skipped because the loop fell behind by > ``CATCH_UP_S``.
        self.ticks = 0
        self.skipped = 0
        self.deadline = time.monotonic()

    def start(self) -> None:
        """Set the first tick's time to now."""
        self.deadline = time.monotonic()

    def next(self) -> None:
        """Count the tick just run and sleep until the next one is due."""
        self.ticks += 1
        self.deadline += self.period
        late = time.monotonic() - self.deadline
        if late < 0:
            time.sleep(-late)
        elif late > CATCH_UP_S:  # a stall: start again from now, no burst of ticks
            self.skipped += int(late / self.period)
            self.deadline = time.monotonic()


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


def xyz(msg: Any) -> FloatArray:
    """Return ``(x, y, z)`` of a ROS point or vector message."""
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
        self.raw_position = xyz(msg.pose.position)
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


def device_parameters(
    transport: Transport,
    device: DevicePreset,
    axis_map: AxisMap | None,
) -> tuple[DevicePreset, AxisMap, list[float] | None]:
    """Return the device preset, axes and home with the node's parameters applied.

    ``scale`` (metres per pose unit), ``axis_map`` (``+x,+y,+z``), ``home`` (``x,y,z``,
    device frame, m; None: the first pose) and, for a preset with a namespace in its
    topics (CRTK), ``device_namespace``; for the nodes and ``fly --input ros``.

    Raises
    ------
    ValueError
        If ``scale`` is not a finite number > 0, ``axis_map``/``home`` do not parse, or
        ``device_namespace`` is not a ROS name.
    """
    if device.namespace is not None:  # a CRTK driver's namespace: device_namespace:=arm2
        device = device.named(str(transport.param("device_namespace", device.namespace)))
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
        The driver (:data:`~safeteleop.apps.ros.devices.DEVICES`).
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
