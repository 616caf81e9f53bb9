"""Haptic device presets for the ROS bridge: the topics, types, units and axes of real drivers.

A preset is data: where the driver publishes the stylus pose, in what unit, where and in
which message type it takes the force, and how its axes map to the world's (for each world
axis x, y, z, the device axis it is). ``safeteleop ros generator --device NAME`` (and
``operator``, ``fly --input ros``) use one; every field stays overridable by the nodes'
private parameters (``_pose_topic``, ``_force_topic``, ``_axis_map``, ``_scale``).

- ``generic``: ``geometry_msgs/PoseStamped`` in metres on ``/phantom/pose``,
  ``geometry_msgs/WrenchStamped`` (newtons) on ``/phantom/force_feedback``; the Touch's raw
  frame (x right, y up, z towards you), so world y (forward) is device −z.
- ``omni``: the omni_common driver (e.g. ``bharatm11/Geomagic_Touch_ROS_Drivers``): the same
  pose topic, already in metres and re-mapped (x right, y away from you, z up: the identity
  map), force as ``omni_msgs/OmniFeedback`` (force and the stylus position) on
  ``/phantom/force_feedback``, buttons as ``omni_msgs/OmniButtonEvent`` on
  ``/phantom/button``.
- ``wpi-geomagic``: the WPI-AIM ``ros_geomagic`` driver in its ``Geomagic`` namespace: pose
  in the device's millimetres and raw frame on ``/Geomagic/pose``, force as
  ``geomagic_control/DeviceFeedback`` (force, position, per-axis locks, all three given) on
  ``/Geomagic/force_feedback``; it publishes at 100 Hz by default.
- ``crtk``: a CRTK driver (sawSensablePhantom's ROS 1 and ROS 2 nodes for a Touch, or any
  CRTK device) in its namespace ``{name}`` (``arm``; the nodes' ``device_namespace``
  parameter): the pose as ``geometry_msgs/PoseStamped`` in metres on
  ``/{name}/measured_cp``, in the device base frame with OpenHaptics axes (x right, y up,
  z towards the user, so world y, forward, is device −z), and the Cartesian force as
  ``geometry_msgs/WrenchStamped`` (N) on ``/{name}/servo_cf``, at the servo rate.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from safeteleop.validation import FloatArray

WRENCH = "geometry_msgs/WrenchStamped"
OMNI_FEEDBACK = "omni_msgs/OmniFeedback"
DEVICE_FEEDBACK = "geomagic_control/DeviceFeedback"


@dataclass(frozen=True)
class DevicePreset:
    """How one haptic device driver talks (see the module docstring).

    Parameters
    ----------
    name : str
        The preset's name.
    pose_topic, force_topic : str
        Where the stylus pose is published and the force is taken.
    force_type : str
        The force message type (``geometry_msgs/WrenchStamped``, ``omni_msgs/OmniFeedback``
        or ``geomagic_control/DeviceFeedback``).
    axis_map : tuple of str
        For each world axis, the device axis and sign it comes from.
    scale : float
        Metres per unit of the pose (0.001 for a pose in millimetres).
    button_topic : str or None
        Where the driver publishes ``omni_msgs/OmniButtonEvent`` (None: no buttons).
    namespace : str or None
        The default of ``{name}`` in the topics (a CRTK driver's namespace, ``arm``); the
        nodes' ``device_namespace`` parameter sets it.
    """

    name: str
    pose_topic: str
    force_topic: str
    force_type: str
    axis_map: tuple[str, ...]
    scale: float = 1.0
    button_topic: str | None = None
    namespace: str | None = None

    def named(self, name: str) -> DevicePreset:
        """Return the preset with ``{name}`` in its topics replaced by ``name``.

        Raises
        ------
        ValueError
            If ``name`` is not a ROS name (a letter, then letters, digits, ``_``).
        """
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
            raise ValueError(f"device_namespace must be a ROS name like 'arm', got {name!r}")
        return replace(
            self,
            namespace=name,
            pose_topic=self.pose_topic.replace("{name}", name),
            force_topic=self.force_topic.replace("{name}", name),
        )

    def force_message(self, transport: Any, force_n: FloatArray, position: FloatArray) -> Any:
        """Return the driver's force message for ``force_n`` (N, device axes).

        Parameters
        ----------
        transport : Transport
            Makes the message and its stamp (:class:`~safeteleop.apps.ros.transport.Transport`:
            ROS 1 or ROS 2).
        force_n : numpy.ndarray
            Force in the device frame, newtons, shape ``(3,)``.
        position : numpy.ndarray
            The stylus position as the driver gave it (its units), shape ``(3,)``: the
            feedback messages carry it (the WPI driver holds it on a locked axis).

        Returns
        -------
        object
            A ``WrenchStamped``, ``OmniFeedback`` or ``DeviceFeedback`` of the transport.
        """
        message = transport.message(self.force_type)
        if self.force_type == WRENCH:
            message.header.stamp = transport.stamp()
            message.header.frame_id = "device"
            target = message.wrench.force
        else:
            target = message.force
            message.position.x, message.position.y, message.position.z = (
                float(x) for x in position
            )
            if self.force_type == DEVICE_FEEDBACK:
                message.lock = [False, False, False]  # the driver reads all three
        target.x, target.y, target.z = (float(f) for f in force_n)
        return message

    def read_force(self, message: Any) -> FloatArray:
        """Return the force (N, device axes) of a force message of this preset."""
        force = message.wrench.force if self.force_type == WRENCH else message.force
        return np.array([force.x, force.y, force.z])


DEVICES = {
    "generic": DevicePreset(
        "generic", "/phantom/pose", "/phantom/force_feedback", WRENCH, ("+x", "-z", "+y")
    ),
    "omni": DevicePreset(
        "omni",
        "/phantom/pose",
        "/phantom/force_feedback",
        OMNI_FEEDBACK,
        ("+x", "+y", "+z"),
        button_topic="/phantom/button",
    ),
    "wpi-geomagic": DevicePreset(
        "wpi-geomagic",
        "/Geomagic/pose",
        "/Geomagic/force_feedback",
        DEVICE_FEEDBACK,
        ("+x", "-z", "+y"),
        scale=0.001,
    ),
    "crtk": DevicePreset(
        "crtk",
        "/{name}/measured_cp",
        "/{name}/servo_cf",
        WRENCH,
        ("+x", "-z", "+y"),
        namespace="arm",
    ),
}
