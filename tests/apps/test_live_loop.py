"""The live loop keeps time: its page in another process, no bursts, the page's own camera."""

import json
import os
import socket
import threading
import time

import numpy as np
import pytest
from websockets.sync.client import connect

from safeteleop.apps.live import LiveSession, PageProcess
from safeteleop.apps.live.process import RemoteSession
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario
from safeteleop.loop.station import ClosedLoop
from tests.waiting import wait_for

SCENARIO = load_scenario()


def session(tmp_path, source="keyboard", plant="point"):
    return LiveSession(
        SCENARIO, plant, condition_for("l2", k=1.0, E_max=0.05), source, tmp_path / "flight.mcap"
    )


def run(live, duration):
    """Run ``live`` in a thread of its own, as ``fly`` does (the loop's thread is raised)."""
    loop = threading.Thread(target=live.run, kwargs={"duration": duration})
    loop.start()
    loop.join()


@pytest.mark.slow
def test_the_page_process_feeds_the_loop_and_is_told_its_state(tmp_path):
    live = session(tmp_path)
    page = PageProcess(live, view=False)
    loop = threading.Thread(target=live.run, daemon=True)
    try:
        assert page._process.pid != os.getpid() and page._process.poll() is None
        assert not page.opened.is_set()
        loop.start()
        url = f"ws://127.0.0.1:{page.port}/{page.token}/ws"
        with connect(url, open_timeout=10) as client:
            feedback = json.loads(client.recv(timeout=5))
            assert wait_for(page.opened.is_set, 5)  # a client is in
            assert feedback["input"] == "keyboard"
            sent = time.monotonic()
            client.send(json.dumps({"d": [0.0, 0.02], "source": "keyboard"}))
            assert wait_for(lambda: live.input.latest()[0][1] == 0.02, 5)
            _, age = live.input.latest()  # stamped on arrival in the loop's process
            assert age < time.monotonic() - sent + 1e-6
            client.send(json.dumps({"law": {"method": "passivity", "k": 2.0, "E_max": 0.1}}))
            assert wait_for(lambda: live.status()["method"] == "passivity k=2", 5)
            # The page's feedback is the loop's state, sent to the other process.
            assert wait_for(
                lambda: json.loads(client.recv(timeout=5))["armed"] == live.status()["armed"], 5
            )
    finally:
        live.stop()
        loop.join(timeout=10)
        page.close()
    assert page._process.returncode == 0


@pytest.mark.slow
def test_the_page_process_ends_when_the_loops_process_goes(tmp_path):
    page = PageProcess(session(tmp_path), view=False)
    page._outbox.close()  # as when the loop's process dies: its pipe closes
    page._process.wait(timeout=20)
    assert page._process.returncode == 0
    page.close()


def test_a_page_that_cannot_start_says_why_in_the_loops_process(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        with pytest.raises(OSError, match=r"(?i)address already in use"):
            PageProcess(session(tmp_path), port=taken.getsockname()[1], view=False)


@pytest.mark.slow
def test_the_page_process_ignores_ctrl_c(tmp_path):
    import signal

    page = PageProcess(session(tmp_path), view=False)
    try:
        os.kill(page._process.pid, signal.SIGINT)  # Ctrl-C reaches the whole group
        time.sleep(1.0)
        assert page._process.poll() is None
    finally:
        page.close()
    assert page._process.returncode == 0


def test_a_stalled_loop_skips_the_lost_ticks_instead_of_bursting(tmp_path, monkeypatch):
    live = session(tmp_path, source="operator")
    real = ClosedLoop.servo
    stall_s = 0.05

    def servo(self, t):
        if abs(t - 0.3) < 1e-9:
            time.sleep(stall_s)  # the loop held up for 50 periods at t = 0.3 s
        return real(self, t)

    monkeypatch.setattr(ClosedLoop, "servo", servo)
    started = time.perf_counter()
    run(live, 1.0)
    wall = time.perf_counter() - started
    stats = live.stats
    periods = stats.periods_us
    # The 50 lost ticks are skipped and counted as missed; none is run in a burst.
    assert stats.skipped >= 45, stats.skipped  # (more where the machine stalls too)
    assert stats.missed >= stats.skipped
    # A burst is a run of back-to-back ticks; one short period (a late tick, then one on
    # time) is not. Without the skip, the 50 lost ticks would run in one burst.
    short = np.concatenate(([0], (periods < 500.0).astype(int), [0]))
    edges = np.flatnonzero(np.diff(short))
    longest_run = int(np.max(edges[1::2] - edges[::2], initial=0))
    assert longest_run <= 2, np.sort(periods)[:10]
    # Simulated time follows the wall clock: the run takes its duration and the stall.
    assert wall >= 1.0 + stall_s - 0.01
    summary = stats.summary()
    assert summary["skipped"] == stats.skipped and summary["ticks"] == 1000


def test_the_loop_asks_for_a_real_time_priority_and_says_what_it_got(tmp_path):
    from safeteleop.io.recording import read_summary

    live = session(tmp_path, source="operator")
    before = os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)
    live.run(duration=0.2)  # in this thread: raised while it runs, then restored
    assert (os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)) == before
    assert live.priority
    if os.geteuid() == 0:  # root (CI): the real-time policy is granted
        assert live.priority.startswith("SCHED_FIFO")
    assert read_summary(tmp_path / "flight.mcap")["loop"]["priority"] == live.priority


@pytest.mark.slow
def test_the_pages_first_person_camera_sees_what_the_loops_model_would(tmp_path):
    pytest.importorskip("safeteleop.loop.quadrotor")  # sets MUJOCO_GL first
    live = session(tmp_path, source="operator", plant="mujoco")
    run(live, 6.0)  # somewhere along the plan
    status = live.status()
    assert np.linalg.norm(np.subtract(status["p"], live.scenario.start_position)) > 0.3
    assert len(status["qpos"]) == live.plant.model.nq
    spec = type(
        "Spec",
        (),
        {
            "scenario": live.scenario,
            "device": live.device,
            "dim": live.dim,
            "condition": live.condition,
            "plant_name": "mujoco",
            "source": "operator",
            "status": status,
        },
    )
    remote = RemoteSession(spec, outbox=None)
    remote.receive(status, [])
    image = remote.plant.render("fpv")
    expected = live.plant.render("fpv")
    assert image.shape == expected.shape
    assert np.mean(np.abs(image.astype(int) - expected.astype(int))) < 1.0
    start = live.scenario.plant("mujoco").render("fpv")  # a model left at the start differs
    assert np.mean(np.abs(start.astype(int) - expected.astype(int))) > 1.0


@pytest.mark.slow
@pytest.mark.parametrize("fpv", [True, False])
def test_the_first_person_image_is_rendered_into_the_log_or_switched_off(tmp_path, fpv):
    pytest.importorskip("safeteleop.loop.quadrotor")  # sets MUJOCO_GL first
    pytest.importorskip("viser")
    live = session(tmp_path, source="operator", plant="mujoco")
    page = PageProcess(live, fpv=fpv)
    try:
        run(live, 4.0)
    finally:
        page.close()
    # Every fifth update of the 20 Hz view, when the page process keeps up: 4 Hz at most.
    if fpv:
        assert 2 <= page.frames <= 4.0 * 4 + 2
    else:
        assert page.frames == 0


class Exploit:
    """Unpickling this would run code in the loop's process."""

    def __reduce__(self):
        return (os.system, ("touch /tmp/safeteleop-pwned",))


def test_the_loops_process_reads_the_page_process_as_untrusted(tmp_path):
    """The page process talks to browsers: its messages are parsed, never unpickled."""
    import multiprocessing
    import pickle

    live = session(tmp_path)
    receiver = PageProcess.__new__(PageProcess)  # only its reading side, on a test pipe
    receiver.session, receiver.opened = live, threading.Event()
    receiver._inbox, writer = multiprocessing.Pipe(duplex=False)
    for frame in (
        pickle.dumps(Exploit()),
        b"\xff\x00",
        b"[1, 2, 3]",
        json.dumps({"law": {"method": "l2", "k": 30.0, "E_max": 0.1}}).encode(),
        json.dumps({"d": [0.0, 0.01], "source": "evil"}).encode(),
        json.dumps({"d": [0.0, 0.02], "source": "keyboard"}).encode(),
        json.dumps(["opened", None]).encode(),
        json.dumps(["closed", [3, 4]]).encode(),
    ):
        writer.send_bytes(frame)
    receiver._feed()  # returns at "closed"
    assert not os.path.exists("/tmp/safeteleop-pwned")
    assert live.pending is None  # k = 30 is beyond the bar's range
    d, _ = live.input.latest()
    np.testing.assert_array_equal(d, [0.0, 0.02])  # the last input (any source reads as keys)
    assert receiver.opened.is_set() and (receiver.refused, receiver.dropped) == (3, 4)
