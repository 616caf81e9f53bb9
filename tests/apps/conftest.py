"""Fixtures of the ROS 2 tests: a DDS domain of each test's own, and a participant in it."""

import os
import random

import pytest


@pytest.fixture
def domain():
    """A domain of this test's own, and the environment the nodes get."""
    number = random.SystemRandom().randrange(1, 200)
    env = dict(os.environ, ROS_DOMAIN_ID=str(number), ROS_LOCALHOST_ONLY="1", PYTHONUNBUFFERED="1")
    env.pop("CYCLONEDDS_URI", None)
    return number, env


@pytest.fixture
def dds(domain):
    """A Cyclone DDS participant in the test's domain (:class:`tests.ros2_standins.Dds`)."""
    from tests import ros2_standins

    participant = ros2_standins.Dds(domain[0])
    yield participant
    participant.close()
