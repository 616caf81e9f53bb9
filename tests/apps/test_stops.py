"""``ros launch``, ``ros2 launch`` and ``fly`` stopped at random moments leave nothing wrong.

Each is started and sent SIGINT or SIGTERM (alternately) at a random moment from 0.05 s
to 6 s after it was started: in the interpreter's start, the imports, the nodes' start,
the flight; the last stop of each comes at 12 s, when it is surely flying. After each:
no traceback, an exit status that says the signal (128 + signum, or −signum when it
landed before the interpreter ran a line of ours), no process of the run left
(:mod:`tests.stopping`), no ``.part``, and every log it announced reads back. A SIGINT
before the handlers are in place meets Python's own start-up handler (its bare
``KeyboardInterrupt``, −2): counted apart (``handlers_in_place``), and rare from 0.05 s.

``SAFETELEOP_STOPS`` sets the number of stops per command (12 in the suite; ``make stops``
runs 50 each and writes the figures to ``tests/artifacts/stops.json``).
"""

import json
import os
import random
import shutil
import signal
import time
from pathlib import Path

import pytest

from tests.ros1_master import own_master
from tests.stopping import stop_once
from tests.waiting import wait_for

pytestmark = pytest.mark.slow

STOPS = int(os.environ.get("SAFETELEOP_STOPS", "12"))
EARLIEST_S, LATEST_S = 0.05, 6.0
FLYING_S = 12.0  # the last stop of each command: running, whatever the machine's load
ARTIFACTS = Path(__file__).parents[1] / "artifacts"
RESULTS: dict[str, list[dict]] = {}


def moments(name):
    """The stops of one command: (signal, seconds after start), from a seed it prints."""
    seed = random.SystemRandom().randrange(2**32)
    print(f"{name}: seed {seed}")
    rng = random.Random(seed)
    signums = [signal.SIGINT, signal.SIGTERM]
    stops = [(signums[i % 2], rng.uniform(EARLIEST_S, LATEST_S)) for i in range(STOPS - 1)]
    return [*stops, (signums[(STOPS - 1) % 2], FLYING_S)]  # the last one well into the flight


def stopped(name, argv, env, cwd, out=None):
    stops = [stop_once(argv, env, after, signum, cwd, out) for signum, after in moments(name)]
    RESULTS[name] = [
        {
            "signal": signal.Signals(s.signum).name,
            "after_s": round(s.after_s, 3),
            "exit": s.code,
            "handlers_in_place": s.handled,
            "traceback": s.traceback,
            "orphans": len(s.orphans),
            "announced_logs": s.announced,
            "unreadable_logs": len(s.unreadable),
            "parts": len(s.parts),
        }
        for s in stops
    ]
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "stops.json").write_text(json.dumps(RESULTS, indent=1))
    dirty = [s.summary() for s in stops if not s.clean]
    assert not dirty, "\n\n".join(dirty)
    return stops


def test_fly_stopped_at_random_moments(tmp_path):
    out = tmp_path / "flights"
    argv = ["fly", "--input", "keyboard", "--port", "0", "--out", str(out)]
    stops = stopped("fly", argv, dict(os.environ, PYTHONUNBUFFERED="1"), tmp_path, out)
    assert sum(s.announced for s in stops) > 0, "no stop came late enough to record"


@pytest.mark.ros
def test_ros_launch_stopped_at_random_moments(tmp_path):
    if shutil.which("roscore") is None or shutil.which("roslaunch") is None:
        pytest.skip("ROS 1 (roscore, roslaunch) is not installed")
    with own_master(tmp_path / "ros_home", PYTHONUNBUFFERED="1") as env:
        stops = stopped("ros launch", ["ros", "launch"], env, tmp_path)
    assert any("safeteleop_generator" in s.output for s in stops), "no stop saw the nodes start"


@pytest.mark.ros2
def test_ros2_launch_stopped_at_random_moments(tmp_path):
    pytest.importorskip("cyclonedds")
    number = random.SystemRandom().randrange(1, 200)
    env = dict(os.environ, ROS_DOMAIN_ID=str(number), ROS_LOCALHOST_ONLY="1", PYTHONUNBUFFERED="1")
    env.pop("CYCLONEDDS_URI", None)
    stopped("ros2 launch", ["ros2", "launch"], env, tmp_path)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_a_signal_while_the_launcher_starts_its_processes_stops_those_started(signum):
    # ros2 launch once left its three nodes flying: a signal after they were started but
    # before the supervisor's handlers were in place unwound the launcher alone.
    import subprocess

    from safeteleop.apps.ros.launch import supervise

    started = []

    def start(spawn):
        started.append(spawn(["sleep", "60"]))
        os.kill(os.getpid(), signum)  # lands here, between two starts
        time.sleep(0.05)
        started.append(spawn(["sleep", "60"]))
        return None

    previous = signal.getsignal(signum)
    assert supervise(start, grace_s=5.0) == 128 + signum
    assert signal.getsignal(signum) is previous  # the launcher's own handler is back
    first, second = started
    assert second is None  # nothing starts once the launch is stopping
    assert first.returncode == -signal.SIGINT  # stopped, and reaped
    with pytest.raises(ProcessLookupError):
        os.killpg(first.pid, 0)
    assert isinstance(first, subprocess.Popen)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_a_node_stopped_while_its_interpreter_starts_stops_cleanly(tmp_path, signum):
    # The launchers once signalled nodes whose Python was still starting: "Fatal Python
    # error: init_interp_main: can't initialize signals", or a bare KeyboardInterrupt.
    # A node now starts with the stops blocked; its own handlers take the pending one.
    import subprocess
    import sys

    from safeteleop.apps.ros.launch import defer_stops

    for _ in range(3):
        node = subprocess.Popen(
            [sys.executable, "-m", "safeteleop", "reproduce", "--out", str(tmp_path / "run")],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            preexec_fn=defer_stops,
        )
        node.send_signal(signum)  # at once: the interpreter has not run a line yet
        output, _ = node.communicate(timeout=60)
        assert node.returncode == 128 + signum, output
        assert "Traceback" not in output and "Fatal" not in output, output


def test_a_node_whose_launcher_is_killed_stops_too(tmp_path):
    # SIGKILL leaves a launcher no time to stop its nodes: the kernel tells them instead
    # (PR_SET_PDEATHSIG), and each stops as on any SIGTERM.
    import subprocess
    import sys

    launcher = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import subprocess, sys, time\n"
            "from safeteleop.apps.ros.launch import defer_stops\n"
            "node = subprocess.Popen([sys.executable, '-m', 'safeteleop', 'reproduce',\n"
            f"    '--out', {str(tmp_path / 'run')!r}], preexec_fn=defer_stops)\n"
            "print(node.pid, flush=True)\n"
            "time.sleep(120)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    node = int(launcher.stdout.readline())
    time.sleep(2.0)  # the node is up and working
    launcher.kill()
    launcher.wait()

    def gone():
        try:
            with open(f"/proc/{node}/stat") as stat:
                return stat.read().split(") ")[1][0] == "Z"  # a zombie: it ended
        except FileNotFoundError:
            return True

    assert wait_for(gone, 30), "the node outlived its launcher"
