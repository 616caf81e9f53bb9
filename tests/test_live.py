"""Fly it live: a real headless Chromium drives the page with the keyboard."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from safeteleop.io.recording import read_log

from .waiting import wait_for

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
try:
    import selenium  # noqa: F401

    MISSING = None if CHROMIUM and DRIVER else "Chromium or chromedriver is not installed"
except ImportError:
    MISSING = "selenium is not installed"
if MISSING and os.environ.get("CI"):
    pytest.fail(f"CI must run the browser test: {MISSING}", pytrace=False)
pytestmark = pytest.mark.skipif(bool(MISSING), reason=str(MISSING))

SCREENSHOTS = Path(__file__).parent / "artifacts"


def status(url):
    with urllib.request.urlopen(url + "status", timeout=5) as response:
        return json.loads(response.read())



@pytest.fixture
def fly(tmp_path):
    process = subprocess.Popen([sys.executable, "-m", "safeteleop", "fly", "--port", "0",
                                "--input", "keyboard", "--out", str(tmp_path)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
    url = None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and url is None:
        line = process.stdout.readline()
        if "open http" in line:
            url = line.split("open ")[1].split(" ")[0]
    assert url, "fly did not print its URL"
    yield process, url, tmp_path
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)


def browser(tmp_path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--enable-unsafe-swiftshader", "--window-size=1400,900",
                 f"--user-data-dir={tmp_path / 'chromium'}"):
        options.add_argument(flag)
    return webdriver.Chrome(service=Service(DRIVER), options=options)


def test_keys_fly_the_uav_to_the_wall_and_closing_the_page_stops_it(fly):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    process, url, out = fly
    assert url.startswith("http://127.0.0.1:")
    driver = browser(out)
    try:
        driver.get(url)
        driver.find_element(By.ID, "bar").click()
        assert wait_for(lambda: status(url)["input"] == "keyboard", 20), "no input from the page"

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
        assert wait_for(lambda: armed() and status(url)["p"][1] > start + 2.0, 30), \
            f"no flight forward: {status(url)}"
        assert wait_for(lambda: armed() and status(url)["force_n"] > 0.05, 20), \
            "no force near the wall"
        forward = status(url)
        ActionChains(driver).key_up(Keys.ARROW_UP).perform()
        holding[0] = False
        time.sleep(1.5)                      # let the 3D view catch up for the picture
        SCREENSHOTS.mkdir(exist_ok=True)
        driver.save_screenshot(str(SCREENSHOTS / "fly_page.png"))
        assert forward["h_min"] > 0.0        # the L2 cue and the operator kept it off the wall
    finally:
        driver.quit()                        # the page goes away: the watchdog must act
    assert wait_for(lambda: "input stale" in status(url)["fault"], 5)
    stale = status(url)
    assert stale["x2d"] == [0.0, 0.0]
    time.sleep(0.5)
    assert status(url)["force_n"] == 0.0     # ramped off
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


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_fly_finishes_its_log_on_sigint_and_sigterm(tmp_path, stop):
    process = subprocess.Popen([sys.executable, "-m", "safeteleop", "fly", "--port", "0",
                                "--input", "operator", "--out", str(tmp_path),
                                "--channel", "delay=0.05,loss=0.2,seed=1"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True)
    try:
        assert wait_for(lambda: any(p.stat().st_size > 100_000
                                    for p in tmp_path.glob("flight-*.mcap.part")), 60)
        os.killpg(process.pid, stop)
        output, _ = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 128 + stop, output     # stopped by the signal, cleanly
    assert "fault onsets" in output and "log" in output
    assert not list(tmp_path.glob("*.part"))           # finished and renamed
    (log,) = tmp_path.glob("flight-*.mcap")
    messages, metadata = read_log(log)
    assert metadata["channel"] == "delay=0.05,loss=0.2,seed=1"
    assert len(messages["/control"]) > 20 and len(messages["/servo"]) > 1000
    from safeteleop.io.recording import read_summary

    summary = read_summary(log)
    assert summary["channel"]["state"]["lost"] > 0 and "loop" in summary
