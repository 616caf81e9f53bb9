"""The study page: a participant flies their trials and answers NASA-TLX in headless Chromium.

``safeteleop study run --input keyboard`` is started as a user starts it; the browser
presses its keys and fills its forms as a participant would, and what lands in
``trials.csv``, ``responses.csv`` and the MCAP logs is read back with the csv module and
the log reader, the weighted TLX recomputed from the choices made.
"""

import csv
import json
import os
import signal
import urllib.request

import pytest

from safeteleop.io.recording import read_log, read_summary
from safeteleop.study.human.protocol import init_study
from safeteleop.study.human.tables import SUBSCALES
from safeteleop.study.human.tlx import PAIRS
from tests.apps.test_live import MISSING, served
from tests.waiting import wait_for

if MISSING and os.environ.get("CI"):
    pytest.fail(f"CI must run the browser test: {MISSING}", pytrace=False)
pytestmark = [pytest.mark.browser, pytest.mark.skipif(bool(MISSING), reason=str(MISSING))]

CONDITIONS = ("raw CBF", "L2 k=1 E_max=0.05")
HOLD_S = 1.0


def small_live_study(root, goal="[0.0, 0.0]", radius="0.1", duration="4.0"):
    """Two conditions, one measured trial each, the goal (default: at the start), the
    weights asked."""
    init_study(root, participants=2, trials=1, practice=0, conditions=list(CONDITIONS), seed=5)
    text = (root / "protocol.toml").read_text()
    for old, new in (
        ("duration_s = 15.0", f"duration_s = {duration}"),
        ("goal = [0.0, 3.6]", f"goal = {goal}"),
        ("goal_radius_m = 0.2", f"goal_radius_m = {radius}"),
        (f"hold_s = {HOLD_S}", f"hold_s = {HOLD_S}"),
        ("countdown_s = 3.0", "countdown_s = 1.0"),
        ("tlx_weights = false", "tlx_weights = true"),
    ):
        assert old in text, old
        text = text.replace(old, new)
    (root / "protocol.toml").write_text(text)


def state(url):
    with urllib.request.urlopen(url + "state", timeout=5) as response:
        return json.loads(response.read())


def phase_is(url, phase, timeout=60.0):
    assert wait_for(lambda: state(url)["phase"] == phase, timeout), f"the page never in {phase}"
    return state(url)


def page_in(browser, phase):
    """Wait until the page itself shows ``phase`` (its socket lags the server by ≤ 50 ms)."""
    script = "return document.getElementById(arguments[0]).classList.contains('on')"
    assert wait_for(lambda: browser.execute_script(script, phase), 30), f"no {phase} panel"


def answer(browser, ratings, pick):
    """Set the six sliders as a participant drags them, choose in each pair, send."""
    for name, value in ratings.items():
        browser.execute_script(
            "const s = document.getElementById(arguments[0]); s.value = arguments[1];"
            "s.dispatchEvent(new Event('input'));",
            f"tlx-{name}",
            str(value),
        )
    submit = browser.find_element("id", "tlx-submit")
    assert not submit.is_enabled()  # the weights are not chosen yet
    for i, pair in enumerate(PAIRS):
        browser.find_element(
            "css selector", f'input[name="pair-{i}"][value="{pick(pair)}"]'
        ).click()
    assert submit.is_enabled(), browser.execute_script("return [touched.size, choices()]")
    submit.click()


def weighted(ratings, pick):
    tally = dict.fromkeys(SUBSCALES, 0)
    for pair in PAIRS:
        tally[pick(pair)] += 1
    return sum(tally[s] * ratings[s] for s in SUBSCALES) / 15


def rows(path):
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def test_a_participant_flies_and_answers_through_the_page(tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    from tests.browsers import headless_chromium

    root = tmp_path / "study"
    small_live_study(root)
    process, url = served(
        ["study", "run", str(root), "--participant", "P02", "--input", "keyboard", "--port", "0"]
    )
    browser = headless_chromium(tmp_path)
    first = {
        "mental": 70,
        "physical": 55,
        "temporal": 20,
        "performance": 35,
        "effort": 60,
        "frustration": 45,
    }
    second = {
        "mental": 10,
        "physical": 0,
        "temporal": 100,
        "performance": 5,
        "effort": 25,
        "frustration": 50,
    }
    try:
        browser.get(url)
        phase_is(url, "welcome")
        page_in(browser, "welcome")
        browser.find_element("id", "begin").click()
        ready = phase_is(url, "ready")
        assert ready["label"] == "Trial 1 of 1" and ready["block"] == 1
        assert "condition" not in json.dumps(ready)  # the participant is not told which
        page_in(browser, "ready")
        keys = ActionChains(browser)
        keys.send_keys(Keys.SPACE).perform()  # Space starts, as a button does
        phase_is(url, "countdown")
        ActionChains(browser).key_down(Keys.ARROW_UP).perform()  # away from the goal
        flying = phase_is(url, "flying")
        assert flying["seconds"] == 4.0
        assert wait_for(lambda: state(url)["live"].get("p", [0, 0])[1] > 0.3, 10)
        ActionChains(browser).key_up(Keys.ARROW_UP).perform()
        result = phase_is(url, "result")
        assert not result["completed"]  # it left the goal and never came back
        phase_is(url, "questionnaire")
        page_in(browser, "questionnaire")
        # A refused answer (a rating off the 5-step scale) is said on the page and asked again.
        browser.execute_script(
            "send({tlx: {position: state.position, scores: arguments[0], choices: arguments[1]}})",
            {**first, "mental": "37"},
            [pair[0] for pair in PAIRS],
        )
        assert wait_for(
            lambda: "mental must be" in browser.find_element("id", "tlx-error").text, 10
        )
        answer(browser, first, lambda pair: pair[0])
        ready = phase_is(url, "ready")
        assert ready["block"] == 2
        page_in(browser, "ready")
        browser.find_element("id", "start").click()
        result = phase_is(url, "result")  # no key: the UAV stays in the goal
        assert result["completed"] and HOLD_S <= result["completion_s"] < HOLD_S + 0.1
        phase_is(url, "questionnaire")
        page_in(browser, "questionnaire")
        answer(browser, second, lambda pair: pair[1])
        phase_is(url, "done")
        assert process.wait(timeout=30) == 0
    finally:
        browser.quit()
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)

    trials = rows(root / "trials.csv")
    assert [(r["participant"], r["position"], r["trial"], r["practice"]) for r in trials] == [
        ("P02", "1", "1", "false"),
        ("P02", "2", "1", "false"),
    ]
    assert {r["input"] for r in trials} == {"keyboard"}
    assert [r["completed"] for r in trials] == ["false", "true"]
    assert float(trials[0]["force_rms_n"]) >= 0.0 and trials[0]["completion_s"] in ("", "nan")
    assert float(trials[1]["min_clearance_m"]) > float(trials[0]["min_clearance_m"])
    schedule = {
        r["position"]: r["condition"]
        for r in rows(root / "schedule.csv")
        if r["participant"] == "P02"
    }
    for row in trials:
        assert row["condition"] == schedule[row["position"]]
        channels, metadata = read_log(root / row["mcap"])
        assert metadata["evaluation"] == "study_trial" and metadata["input"] == "keyboard"
        assert (metadata["participant"], metadata["condition"]) == ("P02", row["condition"])
        assert channels["/control"] and channels["/servo"]
        summary = read_summary(root / row["mcap"])["trial"]
        assert summary["completed"] == (row["completed"] == "true")
        assert summary["min_clearance_m"] == pytest.approx(float(row["min_clearance_m"]), abs=1e-9)

    responses = rows(root / "responses.csv")
    assert [r["position"] for r in responses] == ["1", "2"]
    for row, ratings, pick in zip(
        responses, (first, second), (lambda p: p[0], lambda p: p[1]), strict=True
    ):
        assert {s: int(row[s]) for s in SUBSCALES} == ratings
        assert float(row["raw_tlx"]) == pytest.approx(sum(ratings.values()) / 6)
        assert float(row["weighted_tlx"]) == pytest.approx(weighted(ratings, pick))
        assert row["source"] == "page" and row["condition"] == schedule[row["position"]]

    # A finished participant: the page is not even served, and nothing changes.
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    again, _ = served_or_finished(root)
    assert "P02 has finished" in again
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before


def served_or_finished(root):
    import subprocess
    import sys

    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "safeteleop",
            "study",
            "run",
            str(root),
            "--participant",
            "P02",
            "--input",
            "keyboard",
            "--port",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return done.stdout, done.stderr
