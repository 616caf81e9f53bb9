"""Waiting for something a real process, server or node does, with a deadline."""

import os
import signal
import subprocess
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


def stop_group(process, timeout=20.0):
    """Stop a process started with ``start_new_session=True`` (SIGINT to its group, then
    SIGKILL after ``timeout``); return what it wrote to its piped stdout, if any."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    if process.stdout is None or process.stdout.closed:  # none, or read by communicate()
        return ""
    with process.stdout:
        output = process.stdout.read()
    return output if isinstance(output, str) else output.decode(errors="replace")
