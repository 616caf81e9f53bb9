"""The ROS 1 message types of the haptic device drivers, without building their packages.

The Touch drivers talk in their own types: the omni_common driver subscribes its force as
``omni_msgs/OmniFeedback`` and publishes its buttons as ``omni_msgs/OmniButtonEvent``; the
WPI-AIM driver subscribes ``geomagic_control/DeviceFeedback``. A ROS 1 connection is made
only when both ends agree on the type name and the MD5 sum of its definition, so the
classes are generated here, with ``genpy`` (Debian's ``python3-genpy``, which rospy
depends on), from the ``.msg`` definitions shipped in ``driver_msgs/`` — the same field
lines as the drivers' own files, hence the same MD5 sums (``tests/apps/test_ros.py``
recomputes them from the ROS rule). Nobody has to build ``omni_msgs`` to fly a Touch.
"""

from __future__ import annotations

import functools
import importlib
from importlib import resources
from typing import Any

from safeteleop.apps.ros.ros1.env import import_rospy

#: The driver message types safeteleop ships definitions of.
DRIVER_TYPES = (
    "omni_msgs/OmniFeedback",
    "omni_msgs/OmniButtonEvent",
    "geomagic_control/DeviceFeedback",
)

_SEPARATOR = "\n" + "=" * 80 + "\n"


def definition(type_name: str) -> str:
    """Return the ``.msg`` text of ``type_name`` (``package/Name``) as shipped.

    Raises
    ------
    ValueError
        If safeteleop ships no definition of that type.
    """
    if type_name not in DRIVER_TYPES:
        raise ValueError(f"type_name must be one of {list(DRIVER_TYPES)}, got {type_name!r}")
    package, name = type_name.split("/")
    return (
        resources.files("safeteleop.apps.ros") / "driver_msgs" / package / f"{name}.msg"
    ).read_text()


def _concatenated(type_name: str) -> str:
    """Return the definition with every dependency appended, as ``gendeps --cat`` writes it.

    Dependencies are standard ROS types (``geometry_msgs/Vector3``, ...), whose installed
    Python classes carry their own full text.
    """
    import genmsg
    from genmsg.msg_loader import MsgContext, load_msg_from_string

    text = definition(type_name)
    spec = load_msg_from_string(MsgContext.create_default(), text, type_name)
    parts, seen = [text], set()
    for field_type in spec.types:
        base = genmsg.msgs.bare_msg_type(field_type)
        if genmsg.msgs.is_builtin(base) or base in seen or base == "Header":
            continue
        seen.add(base)
        package, name = base.split("/")
        dependency = getattr(importlib.import_module(f"{package}.msg"), name)
        parts.append(f"MSG: {base}\n{dependency._full_text}")
    return _SEPARATOR.join(parts)


@functools.cache
def message_class(type_name: str) -> Any:
    """Return the ROS 1 message class of ``type_name``, generated from its definition.

    Parameters
    ----------
    type_name : str
        One of :data:`DRIVER_TYPES`.

    Returns
    -------
    type
        A ``genpy.Message`` subclass with the driver's ``_type`` and ``_md5sum``, usable
        with ``rospy.Publisher`` and ``rospy.Subscriber``.
    """
    import_rospy()  # Debian's Python path, where genpy and the std messages live
    from genpy.dynamic import generate_dynamic

    return generate_dynamic(type_name, _concatenated(type_name))[type_name]
