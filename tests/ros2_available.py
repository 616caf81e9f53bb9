"""Whether the ROS 2 tests can run here: the ``[ros2]`` extra (Cyclone DDS) and rosbags.

``MISSING`` says what is not installed ("" when all is); under CI a missing piece fails the
run instead of skipping, and ``MARKS`` are the ROS 2 test modules' ``pytestmark``.
"""

import os

import pytest

try:
    import cyclonedds.domain  # noqa: F401
    import rosbags.typesys  # noqa: F401

    MISSING = ""
except ImportError as error:
    MISSING = f"the [ros2] extra (cyclonedds) or rosbags is not installed: {error}"
if MISSING and os.environ.get("CI"):
    pytest.fail(f"CI must run the ROS 2 tests: {MISSING}", pytrace=False)
MARKS = [pytest.mark.ros2, pytest.mark.skipif(bool(MISSING), reason=MISSING)]
