"""Where ROS 1's Python lives: Debian installs rospy and the message packages outside venvs."""

from __future__ import annotations

import sys
from typing import Any

#: Debian's system site-packages (``apt-get install python3-rospy ...`` puts ROS 1 here).
DEBIAN_PYTHON = "/usr/lib/python3/dist-packages"


def import_rospy() -> Any:
    """Return the ``rospy`` module, adding Debian's Python path if needed.

    Returns
    -------
    module
        ``rospy``.

    Raises
    ------
    ImportError
        When ROS 1 is not installed.
    """
    try:
        import rospy
    except ImportError:
        if DEBIAN_PYTHON not in sys.path:
            sys.path.append(DEBIAN_PYTHON)
        import rospy
    return rospy
