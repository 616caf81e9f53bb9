"""safeteleop replay: a log back into the paper's figures, and into the page."""

import json
import os
import signal
import time
import urllib.request

import pytest
from matplotlib import image

from safeteleop.config.scenario import load_scenario
from safeteleop.study.reproduce import reproduce
from tests.apps.test_live import MISSING as BROWSER
from tests.apps.test_live import SCREENSHOTS, served
from tests.browsers import headless_chromium
from tests.cli import run_cli


@pytest.mark.slow
def test_replay_writes_the_figures_and_serves_the_page(tmp_path):
    reproduce(load_scenario().shortened(3.0), tmp_path)
    log = tmp_path / "logs" / "closed_loop" / "l2_k1_e_max0p05.mcap"
    result = run_cli(
        "replay", str(log), "--figures-only", "--out", str(tmp_path / "figures"), timeout=120
    )
    assert result.returncode == 0, result.stderr
    for name in ("states.png", "forces.png"):
        assert image.imread(tmp_path / "figures" / name).std() > 0.05
    process, url = served(
        ["replay", str(log), "--port", "0", "--out", str(tmp_path / "again"), "--speed", "0.2"]
    )  # 15 s of page for the browser to see
    try:
        time.sleep(1.0)
        with urllib.request.urlopen(url + "status", timeout=5) as response:
            status = json.loads(response.read())
        assert status["input"] == "replay" and status["t"] > 0
        with urllib.request.urlopen(url, timeout=5) as response:
            assert b"safeteleop" in response.read()
        assert status["E_max"] == 0.05  # the flight's tank, from the log
        assert status["armed"] and status["collisions"] == 0
        if BROWSER is None:
            driver = headless_chromium(tmp_path)
            try:  # only a replay's controls, its values
                driver.get(url)
                time.sleep(4.0)
                from selenium.webdriver.common.by import By

                assert not driver.find_element(By.ID, "law").is_displayed()
                assert not driver.find_element(By.ID, "keys").is_displayed()
                assert not driver.find_element(By.ID, "arm").is_displayed()
                assert "input: replay" in driver.find_element(By.ID, "source").text
                driver.switch_to.frame("view")
                text = driver.find_element(By.TAG_NAME, "body").text
                assert "replayed from the log" in text and "loop period" not in text
                assert "E / E_max" in text and "/ 0.050" in text
                driver.switch_to.default_content()
                SCREENSHOTS.mkdir(exist_ok=True)
                driver.save_screenshot(str(SCREENSHOTS / "replay_page.png"))
            finally:
                driver.quit()
    finally:
        os.killpg(process.pid, signal.SIGINT)
        process.wait(timeout=30)


def test_replay_never_opens_a_path_named_inside_the_log(tmp_path):
    import numpy as np

    from safeteleop.io.recording import McapRecorder
    from safeteleop.loop.station import ControlStep

    log = tmp_path / "crafted.mcap"
    metadata = {
        "scenario": "elsewhere",
        "scenario_source": "/dev/zero",
        "dt": "0.05",
        "condition": "L2 k=1 E_max=0.05",
    }
    with McapRecorder(log, metadata) as recorder:
        for i in range(20):
            zero = np.zeros(2)
            recorder.control(
                ControlStep(
                    t=i * 0.05,
                    p=np.array([0.0, 0.1 * i]),
                    v=zero,
                    x2d=zero,
                    u_ref=zero,
                    u_cbf=zero,
                    F_ref=zero,
                    F=zero,
                    energy=0.0,
                    h=np.array([4.0 - 0.1 * i]),
                    d_m=zero,
                    force_n=zero,
                )
            )
    started = time.monotonic()
    result = run_cli(
        "replay", str(log), "--figures-only", "--out", str(tmp_path / "figures"), timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert "not shipped" in result.stdout
    assert time.monotonic() - started < 60
    assert (tmp_path / "figures" / "states.png").exists()
