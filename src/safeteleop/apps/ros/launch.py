"""Launching the three nodes: a supervisor that stops every process it started.

``safeteleop ros launch`` (roslaunch, :mod:`.ros1.bridge`) and ``ros2 launch`` (one
process per node, :mod:`.ros2.bridge`) start and wait for their processes with
:func:`supervise`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

#: How :func:`supervise` starts a process: ``spawn(argv, **popen_options)``.
Spawn = Callable[..., Any]

#: The signals that stop a node.
STOPS = {2, 15}  # SIGINT, SIGTERM


def defer_stops() -> None:
    """Block SIGINT and SIGTERM in a process about to become a node (a ``preexec_fn``).

    The mask survives ``exec``: a stop sent while the node's interpreter starts (before
    any handler of its own can exist, when Python would print a bare
    ``KeyboardInterrupt`` or die of it) stays pending until the command line's
    ``signals.install`` unblocks it, and then stops the node cleanly. SIGINT's action is
    reset to the default too (a launcher in the background has it ignored, and a node
    would inherit that). And the node is sent SIGTERM if its launcher dies, even by
    SIGKILL (Linux's ``PR_SET_PDEATHSIG``): a node is never left flying on its own.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_BLOCK, STOPS)
    _die_with_parent()


def _die_with_parent() -> None:
    """Have the kernel send this process SIGTERM when its parent thread ends (Linux)."""
    import ctypes
    import os
    import sys

    if not sys.platform.startswith("linux"):  # pragma: no cover - the launchers are Linux's
        return
    parent = os.getppid()
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, 15, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the call: nobody would send it
        os.kill(os.getpid(), 15)


#: ``prctl`` option: the signal a process gets when its parent dies.
PR_SET_PDEATHSIG = 1


def supervise(start: Callable[[Spawn], Sequence[Any] | None], grace_s: float = 20.0) -> int:
    """Start the launched processes and wait for them; on SIGINT or SIGTERM stop them all.

    The launcher's signal handlers are in place before the first process starts, so a
    signal at any moment of the start is the supervisor's: every process started by then
    is stopped and no further one starts. ``start(spawn)`` starts the processes through
    ``spawn(argv, **popen_options)`` and returns those whose end ends the launch (None:
    all); ``spawn`` returns the process, or None once the launch is stopping.

    Each process leads its own process group (``start_new_session=True``: roslaunch, or
    one ROS 2 node; roslaunch starts each of its nodes in a session of its own and stops
    them itself), so a signal to the launcher alone reaches them only through here: each
    is given SIGINT (its own clean shutdown). When a required process
    ends, the others are stopped too. The launcher returns only once no process of any
    group is left, escalating to SIGINT again, SIGTERM and SIGKILL after ``grace_s``
    each (a process that ignores SIGINT is still stopped).

    Parameters
    ----------
    start : callable
        Starts the processes with the ``spawn`` it is given; returns the required ones.
    grace_s : float
        How long each escalation step waits, s.

    Returns
    -------
    int
        The exit status of the first required process to end, or 128 plus the signal
        that stopped the launcher.
    """
    import os
    import signal
    import subprocess

    processes: list[Any] = []
    received: list[int] = []

    def stop_all() -> None:
        for process in processes:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)

    def forward(signum: int, _frame: object) -> None:
        received.append(signum)
        stop_all()

    def spawn(argv: Sequence[str], **options: Any) -> Any:
        if received:
            return None
        process = subprocess.Popen(list(argv), start_new_session=True, **options)
        processes.append(process)  # a signal during Popen: it is stopped below, with the rest
        return process

    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    code = 1
    try:
        required = start(spawn)
        watched = list(processes if required is None else required)
        while not received:  # a signal (every process already told): the escalation below
            ended = [process.poll() for process in watched]
            if any(status is not None for status in ended):
                code = next(status for status in ended if status is not None)
                stop_all()  # a required one ended by itself: the others go too
                break
            time.sleep(0.1)
    finally:
        stop_all()
        for process in processes:
            for escalation in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
                if _group_gone(process, grace_s):
                    break
                try:
                    os.killpg(process.pid, escalation)
                except ProcessLookupError:
                    break
            process.wait()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return 128 + received[0] if received else code


def _group_gone(leader: Any, timeout_s: float) -> bool:
    """Return whether no process of ``leader``'s group is left, waiting up to ``timeout_s``.

    The leader is reaped as it ends (a zombie still counts as a member of its group).
    """
    import os

    group = leader.pid
    deadline = time.monotonic() + timeout_s
    while True:
        leader.poll()
        try:
            os.killpg(group, 0)
        except ProcessLookupError:
            return True
        except PermissionError:  # pragma: no cover - a group we may not signal
            return False
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.1)
