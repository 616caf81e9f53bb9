"""Fly it live: a real headless Chromium drives the page with the keyboard."""

import json
import os
import re
import signal
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from safeteleop.io.recording import read_log
from tests.browsers import CHROMIUM, DRIVER, headless_chromium
from tests.cli import start_cli
from tests.waiting import wait_for

try:
    import selenium  # noqa: F401

    MISSING = None if CHROMIUM and DRIVER else "Chromium or chromedriver is not installed"
except ImportError:
    MISSING = "selenium is not installed"
if MISSING and os.environ.get("CI"):
    pytest.fail(f"CI must run the browser test: {MISSING}", pytrace=False)
pytestmark = [pytest.mark.browser, pytest.mark.skipif(bool(MISSING), reason=str(MISSING))]

SCREENSHOTS = Path(__file__).parents[1] / "artifacts"


def status(url):
    with urllib.request.urlopen(url + "status", timeout=5) as response:
        return json.loads(response.read())


def served(argv, env=None):
    """Start ``safeteleop ARGV`` (its own session) and return it with the URL it prints."""
    process = start_cli(*argv, text=True, env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        assert line, f"{argv[0]} ended before serving"
        found = re.search(r"open (http\S+/)[ ;]", line)
        if found:
            return process, found.group(1)
    os.killpg(process.pid, signal.SIGKILL)
    raise AssertionError(f"{argv[0]} did not print its URL")


@pytest.fixture
def fly(tmp_path):
    process, url = served(["fly", "--port", "0", "--input", "keyboard", "--out", str(tmp_path)])
    yield process, url, tmp_path
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)


def test_keys_fly_the_uav_to_the_wall_and_closing_the_page_stops_it(fly):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    process, url, out = fly
    assert url.startswith("http://127.0.0.1:")
    driver = headless_chromium(out)
    try:
        driver.get(url)
        driver.find_element(By.ID, "bar").click()
        assert wait_for(lambda: status(url)["input"] == "keyboard", 20), "no input from the page"
        # The 3D view, on its own port behind the page's token, is open in the page.
        assert wait_for(lambda: status(url).get("viewers", 0) >= 1, 30), status(url)
        time.sleep(4.0)  # the 3D view drew (a software renderer), for the pictures

        holding = [False]

        def armed():
            # A page stall (loading the 3D view on a software renderer) is an input fault:
            # let go, re-arm with Space, as a user does when the bar shows "arm (Space)".
            if status(url)["fault"] != "":
                if holding[0]:
                    ActionChains(driver).key_up(Keys.ARROW_UP).perform()
                    time.sleep(0.2)
                ActionChains(driver).send_keys(Keys.SPACE).perform()
                time.sleep(0.3)
                if holding[0]:
                    ActionChains(driver).key_down(Keys.ARROW_UP).perform()
            return status(url)["fault"] == "" and status(url)["armed"]

        assert wait_for(armed, 20), f"the page never armed the loop: {status(url)}"
        start = status(url)["p"][1]
        ActionChains(driver).key_down(Keys.ARROW_UP).perform()
        holding[0] = True
        assert wait_for(lambda: armed() and status(url)["p"][1] > start + 2.0, 30), (
            f"no flight forward: {status(url)}"
        )
        assert wait_for(lambda: armed() and status(url)["force_n"] > 0.05, 20), (
            "no force near the wall"
        )
        forward = status(url)
        time.sleep(0.6)  # the chase camera and the arrows caught up
        SCREENSHOTS.mkdir(exist_ok=True)
        driver.save_screenshot(str(SCREENSHOTS / "fly_page.png"))
        assert forward["h_min"] > 0.0  # stopped at the first cue: still off the wall
        # The keys command velocity whatever the cue says: held on, the UAV hits the wall,
        # and the page says so while it lasts.
        assert wait_for(lambda: armed() and status(url)["colliding"], 30), status(url)
        assert wait_for(lambda: "COLLISION" in driver.find_element(By.ID, "alarm").text, 5)
        time.sleep(0.6)
        driver.save_screenshot(str(SCREENSHOTS / "fly_collision.png"))
        ActionChains(driver).key_up(Keys.ARROW_UP).perform()
        holding[0] = False
        # Keyboard input: the bar shows the keys; a refused re-arm is said, "armed" is not.
        assert driver.find_element(By.ID, "keys").is_displayed()
        assert "(armed)" not in driver.find_element(By.ID, "fault").text
        # The loop's measured timing is on the bar: the share of late ticks, as the loop
        # counts them (the status' own numbers).
        late = driver.find_element(By.ID, "late").text
        loop = status(url)["loop"]
        assert late.startswith("late ticks ") and late.endswith(" %"), late
        expected = 100 * loop["missed"] / (loop["ticks"] + loop["skipped"])
        assert abs(float(late.split()[2]) - expected) < 2.0, (late, loop)
    finally:
        driver.quit()  # the page goes away: the watchdog must act
    assert wait_for(lambda: "input stale" in status(url)["fault"], 5)
    stale = status(url)
    assert stale["x2d"] == [0.0, 0.0]
    time.sleep(0.5)
    assert status(url)["force_n"] == 0.0  # ramped off
    os.killpg(process.pid, signal.SIGINT)
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 130, output
    logs = list(out.glob("flight-*.mcap"))
    assert len(logs) == 1, output
    messages, metadata = read_log(logs[0])
    assert metadata["input"] == "keyboard"
    y = np.array([m["p"][1] for m in messages["/control"]])
    assert y.max() > start + 2.0
    assert len(messages["/servo"]) > 1000
    assert messages["/collisions"] and messages["/collisions"][0]["active"] is True


def test_with_shared_autonomy_holding_up_stops_the_uav_at_the_wall_with_the_cue_on(tmp_path):
    """``fly --authority shared``: the keys command velocity into the wall, the UAV flies
    the CBF-filtered command, stops at the wall and stays there, the force still on."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import Select

    process, url = served(
        [
            "fly",
            "--port",
            "0",
            "--input",
            "keyboard",
            "--authority",
            "shared",
            "--out",
            str(tmp_path),
        ]
    )
    driver = headless_chromium(tmp_path)
    try:
        driver.get(url)
        driver.find_element(By.ID, "bar").click()
        assert (
            Select(driver.find_element(By.ID, "authority")).first_selected_option.text == "shared"
        )
        assert wait_for(lambda: status(url)["input"] == "keyboard", 20), "no input from the page"
        time.sleep(6.0)

        def armed():
            if status(url)["fault"] != "":
                ActionChains(driver).key_up(Keys.ARROW_UP).perform()
                time.sleep(0.2)
                ActionChains(driver).send_keys(Keys.SPACE).perform()
                time.sleep(0.3)
                ActionChains(driver).key_down(Keys.ARROW_UP).perform()
            return status(url)["fault"] == "" and status(url)["armed"]

        assert wait_for(armed, 20), f"the page never armed the loop: {status(url)}"
        assert "shared" in status(url)["method"]
        ActionChains(driver).key_down(Keys.ARROW_UP).perform()
        assert wait_for(lambda: armed() and status(url)["h_min"] < 0.3, 40), (
            f"the UAV never reached the wall: {status(url)}"
        )
        held = []
        for _ in range(16):  # 8 s more of ↑ held: stopped at the wall
            time.sleep(0.5)
            armed()
            held.append(status(url))
        SCREENSHOTS.mkdir(exist_ok=True)
        driver.save_screenshot(str(SCREENSHOTS / "fly_shared.png"))
        ActionChains(driver).key_up(Keys.ARROW_UP).perform()
    finally:
        driver.quit()
    assert not any(step["colliding"] for step in held), held[-1]
    assert min(step["h_min"] for step in held) >= 0.0
    assert max(step["h_min"] for step in held[4:]) < 0.1  # at the wall, not short of it
    assert all(step["force_n"] > 0.05 for step in held[4:]), "the cue went off"
    assert all(step["x2d"][1] > 0.1 for step in held[4:])  # the person still pushing
    os.killpg(process.pid, signal.SIGINT)
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 130, output
    messages, _ = read_log(next(tmp_path.glob("flight-*.mcap")))
    assert min(min(m["h"]) for m in messages["/control"]) >= 0.0
    assert not any(m["active"] for m in messages.get("/collisions", []))


#: A gamepad for a browser without one: ``navigator.getGamepads`` replaced before the
#: page's script runs; the stick is ``window.stick``, and every rumble the page asks for
#: is kept with the force the page had then (``window.rumbles``: [magnitude, |F| N]).
VIRTUAL_GAMEPAD = """
window.stick = [0, 0];
window.rumbles = [];
const pad = {id: "virtual pad", index: 0, connected: true, buttons: [],
  get axes() { return window.stick; },
  vibrationActuator: {playEffect: (kind, effect) => {
    window.rumbles.push([effect.strongMagnitude, lastForce]);
    return Promise.resolve("complete");
  }}};
navigator.getGamepads = () => [pad];
"""


def test_a_gamepad_flies_the_uav_and_rumbles_with_the_force(tmp_path):
    process, url = served(["fly", "--port", "0", "--input", "gamepad", "--out", str(tmp_path)])
    driver = None
    try:
        driver = headless_chromium(tmp_path)
        driver.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": VIRTUAL_GAMEPAD})
        driver.get(url)
        assert wait_for(lambda: status(url)["input"] == "gamepad", 20), status(url)

        def armed():
            if status(url)["fault"] != "":
                driver.execute_script("window.stick = [0, 0];")  # at rest to re-arm
                time.sleep(0.2)
                driver.execute_script("dispatchEvent(new KeyboardEvent('keydown', {key: ' '}));")
                time.sleep(0.3)
            return status(url)["fault"] == "" and status(url)["armed"]

        assert wait_for(armed, 20), status(url)
        now = status(url)
        start = now["p"][1]
        d_forward = 0.0
        for _ in range(100):  # stick forward: the stylus forward
            driver.execute_script("window.stick = [0, -1];")
            if armed():
                now = status(url)
                d_forward = max(d_forward, now["x2d"][1])
                # Near the wall (the step of the stick alone asks the CBF for a brief force:
                # u_ref = x2d/dt is more acceleration than it allows 4 m from the wall).
                if now["force_n"] > 0.15 and now["p"][1] > start + 1.0:
                    break
            time.sleep(0.2)
        assert d_forward > 0.0 and now["p"][1] > start + 1.0, now
        assert now["force_n"] > 0.15, "no force near the wall"
        rumbles = driver.execute_script("return window.rumbles;")
        driver.execute_script("window.stick = [0, 0];")
    finally:
        if driver is not None:
            driver.quit()
        os.killpg(process.pid, signal.SIGINT)
        process.communicate(timeout=30)
    assert rumbles, "the page never asked the gamepad to rumble"
    magnitude, force = np.array(rumbles).T
    assert np.all(force > 0.05)  # only with a force to feel
    np.testing.assert_allclose(magnitude, np.minimum(1.0, force / 3.3), rtol=1e-12)
    assert magnitude.max() > 0.15 / 3.3


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_fly_finishes_its_log_on_sigint_and_sigterm(tmp_path, stop):
    process = start_cli(
        "fly",
        "--port",
        "0",
        "--input",
        "operator",
        "--no-page",
        "--out",
        str(tmp_path),
        "--channel",
        "delay=0.05,loss=0.2,seed=1",
        text=True,
    )
    try:
        assert wait_for(
            lambda: any(p.stat().st_size > 100_000 for p in tmp_path.glob("flight-*.mcap.part")), 60
        )
        os.killpg(process.pid, stop)
        output, _ = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 128 + stop, output  # stopped by the signal, cleanly
    assert "fault onsets" in output and "log" in output
    assert not list(tmp_path.glob("*.part"))  # finished and renamed
    (log,) = tmp_path.glob("flight-*.mcap")
    messages, metadata = read_log(log)
    assert metadata["channel"] == "delay=0.05,loss=0.2,seed=1"
    assert len(messages["/control"]) > 20 and len(messages["/servo"]) > 1000
    from safeteleop.io.recording import read_summary

    summary = read_summary(log)
    assert summary["channel"]["state"]["lost"] > 0 and "loop" in summary
