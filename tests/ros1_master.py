"""A roscore of one's own on the loopback, for the ROS 1 tests and the ROS benchmark."""

import contextlib
import os
import signal
import socket
import subprocess
import time


def free_port():
    """A TCP port of the loopback that nothing listens on (when asked)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def master_env(port, ros_home, **extra):
    """This process's environment, with ROS 1 pointed at a roscore on ``port`` of the loopback."""
    return dict(
        os.environ,
        ROS_MASTER_URI=f"http://127.0.0.1:{port}",
        ROS_IP="127.0.0.1",
        ROS_HOSTNAME="127.0.0.1",
        ROS_HOME=str(ros_home),
        **extra,
    )


def start_roscore(port, env):
    """``roscore -p PORT``, silent, in a session of its own (stopped by signalling its group)."""
    return subprocess.Popen(
        ["roscore", "-p", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def listening(port, timeout_s=30.0):
    """Return whether something listens on ``port`` of the loopback within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as probe:
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.1)
    return False


@contextlib.contextmanager
def own_master(ros_home, **extra):
    """A roscore of its own for one test (nothing of another test's nodes on it)."""
    port = free_port()
    env = master_env(port, ros_home, **extra)
    core = start_roscore(port, env)
    try:
        if not listening(port):
            raise RuntimeError(f"roscore did not start on port {port}")
        yield env
    finally:
        os.killpg(core.pid, signal.SIGINT)
        core.wait(timeout=30)
