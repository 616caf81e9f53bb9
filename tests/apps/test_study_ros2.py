"""A study flown with a ROS 2 haptic device: the stylus over DDS, the page in Chromium.

The participant starts each trial on the page; the stand-in Touch driver's pose flies the
UAV, and the force it is sent is the trial's device output during a trial and zero
between trials (never the last force of the trial just ended).
"""

import csv
import os
import signal
import time

import numpy as np
import pytest

from tests.apps.test_live import MISSING as BROWSER_MISSING
from tests.apps.test_live import served
from tests.ros2_available import MARKS, MISSING
from tests.study.test_study_page import page_in, phase_is, small_live_study, state

pytestmark = [
    *MARKS,
    pytest.mark.browser,
    pytest.mark.skipif(bool(BROWSER_MISSING), reason=str(BROWSER_MISSING)),
]

if not MISSING:
    from tests import ros2_standins as ros2


def force_of(message):
    return np.array([message.wrench.force.x, message.wrench.force.y, message.wrench.force.z])


def test_a_study_flown_with_a_ros2_device(domain, dds, tmp_path):
    from tests.browsers import headless_chromium

    _, env = domain
    root = tmp_path / "study"
    small_live_study(root, goal="[0.0, 3.6]", radius="0.2", duration="7.0")
    rest = np.array([0.01, 0.02, -0.01])  # the home: resting away from the origin
    stylus = {"at": rest}
    device = ros2.StandInDevice(dds, lambda t: stylus["at"])
    device.start()
    argv = ["study", "run", str(root), "--participant", "P01", "--input", "ros2", "--port", "0"]
    process, url = served(argv, env=env)
    browser = headless_chromium(tmp_path)
    try:
        browser.get(url)
        page_in(browser, "welcome")
        browser.find_element("id", "begin").click()
        for block in (1, 2):
            page_in(browser, "ready")
            assert state(url)["block"] == block
            stylus["at"] = rest
            browser.find_element("id", "start").click()
            phase_is(url, "flying")
            flying = time.monotonic()
            stylus["at"] = rest + [0.0, 0.0, -0.06]  # pushed away from the person: forward
            phase_is(url, "result", timeout=30)
            ended = time.monotonic()
            stylus["at"] = rest
            time.sleep(0.5)
            felt = [(t, force_of(m)) for t, m in device.felt]
            during = [f for t, f in felt if flying + 0.5 < t < ended - 0.1]
            after = [f for t, f in felt if t > ended + 0.2]
            assert len(during) > 500, f"block {block}: {len(during)} forces during the trial"
            assert max(np.linalg.norm(f) for f in during) > 0.05, "the wall was not felt"
            assert len(after) > 10 and all(np.linalg.norm(f) == 0.0 for f in after)
            page_in(browser, "questionnaire")
            for name in ("mental", "physical", "temporal", "performance", "effort", "frustration"):
                browser.execute_script(
                    "const s = document.getElementById(arguments[0]); s.value = '40';"
                    "s.dispatchEvent(new Event('input'));",
                    f"tlx-{name}",
                )
            for i in range(15):
                browser.find_element("css selector", f'input[name="pair-{i}"]').click()
            browser.find_element("id", "tlx-submit").click()
        phase_is(url, "done")
        assert process.wait(timeout=30) == 0
    finally:
        browser.quit()
        device.stop()
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    with (root / "trials.csv").open(newline="") as file:
        trials = list(csv.DictReader(file))
    assert [r["input"] for r in trials] == ["ros2", "ros2"]
    assert all(float(r["min_clearance_m"]) < 1.0 for r in trials)  # it flew 3 m forward
