"""Waiting for something a real process, server or node does, with a deadline."""

import time


def wait_for(predicate, timeout=5.0):
    """Return True as soon as ``predicate()`` holds, False after ``timeout`` seconds.

    A predicate that raises ``OSError`` (a server not up yet) counts as not holding.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if predicate():
                return True
        except OSError:
            pass
        time.sleep(0.05)
    return False
