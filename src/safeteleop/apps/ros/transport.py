"""What a bridge node needs of its middleware, and the names it speaks on.

A node (:mod:`.nodes`) asks its :class:`Transport` for messages by type name,
subscriptions, publishers, timers, parameters and a clock; ROS 1's is
:class:`~safeteleop.apps.ros.ros1.bridge.Ros1Transport` (rospy), ROS 2's
:class:`~safeteleop.apps.ros.ros2.bridge.Ros2Transport` (DDS). Type names are written the
ROS 1 way (``geometry_msgs/PoseStamped``); a ROS 2 transport reads them as
``geometry_msgs/msg/PoseStamped``. The message objects of both transports have the same
fields (ROS 2's ``Header`` has no ``seq``, which nothing here uses).

Transport profiles (what a topic is for; each transport maps them to its own settings):

- publishers: ``stream`` (forces, setpoints, odometry, poses: the latest matters),
  ``sensor_data`` (a UAV stand-in's state where the real stack publishes it so, MAVROS),
  ``record`` (``/safeteleop/state``: every message matters), ``diagnostics``;
- subscriptions: ``latest`` (inputs sampled by a loop: only the newest is kept) and
  ``events`` (buttons, re-arm requests: none may be lost).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from safeteleop.apps.ros.devices import DevicePreset
from safeteleop.apps.ros.uavs import (
    UAVS,
    UavPreset,
)

if TYPE_CHECKING:
    pass


#: The topic a re-arm request (``std_msgs/Empty``) comes on.
ARM_TOPIC = "/safeteleop/arm"


#: The omni_common driver's button message.
BUTTON_TYPE = "omni_msgs/OmniButtonEvent"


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
        """Return the topics of a device preset and a UAV preset (their default names)."""
        if device.namespace is not None:
            device = device.named(device.namespace)
        uav = uav.named(None)
        return cls(
            pose=device.pose_topic,
            force=device.force_topic,
            odom=uav.odom_topic,
            cmd_vel=uav.command_topic,
            uav_pose=uav.pose_topic,
            velocity=uav.velocity_topic,
        )
