import os
import signal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "default", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "ci",
    max_examples=500,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci" if os.environ.get("CI") else "default")

# The tests stop real processes with SIGINT (Ctrl-C) and check how they finish. A suite
# started in the background of a non-interactive shell inherits SIGINT ignored, and so
# would every process it starts (Python keeps an ignored SIGINT ignored): give them the
# default disposition back, so that Ctrl-C means in the tests what it means at a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


TESTS = Path(__file__).parent
#: Test files outside ``tests/apps`` whose tests start processes and stop them with
#: signals, or flush logs against the clock: with ``tests/apps`` and every ``ros``,
#: ``ros2`` and ``browser`` test they are ``realtime``, the tier ``make test`` runs one
#: test at a time (the rest runs on every core, ``pytest-xdist``).
REALTIME_FILES = {"io/test_logs.py", "study/test_reproduce.py", "study/test_sweep.py"}
REALTIME_MARKS = ("ros", "ros2", "browser")


def pytest_collection_modifyitems(config, items):
    """Mark the tests that share the machine badly as ``realtime`` (see REALTIME_FILES)."""
    for item in items:
        where = item.path.relative_to(TESTS).as_posix()
        if (
            where.startswith("apps/")
            or where in REALTIME_FILES
            or any(item.get_closest_marker(mark) for mark in REALTIME_MARKS)
        ):
            item.add_marker(pytest.mark.realtime)
