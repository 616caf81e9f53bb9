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


def best_rate_hz(times, window_s=0.5):
    """The highest rate of a stream over any ``window_s`` of its arrival ``times`` (s).

    A node that publishes on every servo tick reaches its rate in some window even on a
    shared machine that now and then takes the CPU away from the nodes or from the test
    for a while (measured, one CI run gave a 3 s average of 646 Hz for a 1 kHz stream);
    one that publishes slower, or per control step, cannot: a window counts only what
    arrived in it, and delivery delayed by up to D raises a window's count by at most
    the rate times D (a 850 Hz stream batched by 20 ms shows at most 884 Hz in 0.5 s).
    The sustained rate is the benchmarks' to measure (``make bench``).
    """
    import numpy as np

    times = np.sort(np.asarray(times, dtype=float))
    if len(times) < 2 or times[-1] - times[0] < window_s:
        raise ValueError(f"times must span at least window_s = {window_s} s")
    starts = times[times <= times[-1] - window_s]
    counts = np.searchsorted(times, starts + window_s, side="left") - np.searchsorted(
        times, starts, side="left"
    )
    return float((counts.max() - 1) / window_s)
