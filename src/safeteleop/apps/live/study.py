"""The study page: a participant flies their trials and answers NASA-TLX in the browser.

``safeteleop study run DIR --participant ID --input keyboard|gamepad|ros|ros2`` serves one
page (``http://127.0.0.1:PORT/TOKEN/``, behind the live page's
:class:`~safeteleop.apps.live.page.PageGate`) that takes the participant through their
remaining steps (:func:`~safeteleop.study.human.runner.remaining`) without the
experimenter touching the keyboard between them:

- *welcome*: the protocol's welcome text; the participant starts when ready;
- *ready*: which block and trial this is (practice or measured; never which condition)
  and the trial's instructions, until the participant presses Start (Space, a click or a
  gamepad button);
- *countdown*: ``countdown_s`` seconds;
- *flying*: a real-time :class:`~safeteleop.apps.live.session.LiveSession` of the
  block's condition (its own MCAP log), seen from above — the obstacles (the barriers
  sampled in the plane of the start and the goal), the goal, the UAV and the force —
  until the goal has been held ``hold_s`` or the time limit;
- *result*: the trial's outcome, briefly; its row is then in ``trials.csv``;
- *questionnaire*, after each block: the NASA-TLX form (six ratings, 0–100 in steps of
  5; with ``tlx_weights`` the 15 pairwise comparisons), checked by
  :func:`~safeteleop.study.human.tlx.scored` and appended to ``responses.csv``; a refused
  answer is shown on the page and asked again;
- *done*.

The page is light (a canvas and a form, 20 Hz updates), so it is served from the loop's
own process. One input (:class:`StudyInput`) lasts across the trials: a ROS device stays
subscribed between them and feels zero force while no trial flies. A cut session (Ctrl-C,
a crash) leaves the trial's log without a row, which the next run keeps aside and flies
again, as :mod:`~safeteleop.study.human.runner` does for simulated participants.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from importlib import resources
from typing import Any

import numpy as np

from safeteleop.apps.live.page import SOURCES, GatedPage, read_message
from safeteleop.apps.live.session import InputChannel, LiveSession
from safeteleop.io.recording.schemas import strict_json
from safeteleop.law.cbf.barriers import barrier_values
from safeteleop.study.human.runner import (
    Step,
    Study,
    new_log,
    record,
    remaining,
    trial_metadata,
)
from safeteleop.study.human.tables import SUBSCALES
from safeteleop.study.human.tlx import PAIRS, scored
from safeteleop.study.human.trial import TrialTrace, trial_metrics

logger = logging.getLogger(__name__)

#: The inputs a person flies a study with (the page's keys or stick, or a device).
LIVE_INPUTS = ("keyboard", "gamepad", "ros", "ros2")
#: How long the page shows a trial's outcome, s.
RESULT_S = 2.0
#: Cells per side of the page's map of the obstacles.
MAP_CELLS = 96
#: Between trials a device is sent zero force this often, s (its driver renders the
#: latest force it got, and some drivers drop the force of a silent stream).
REST_PERIOD_S = 0.01


def obstacle_map(study: Study, cells: int = MAP_CELLS) -> dict[str, Any]:
    """Return the page's map: where the barriers are negative, around the start and goal.

    The square covers the start and the goal with 1 m to spare, in the plane of the first
    two axes through the goal (a 3-D scenario is seen from above); each of ``cells`` ×
    ``cells`` cells is blocked when a barrier is negative at its centre.

    Parameters
    ----------
    study : Study
        The study (its scenario and goal).
    cells : int
        Cells per side.

    Returns
    -------
    dict
        ``x0``, ``y0`` (the square's corner, m), ``size`` (its side, m), ``cells`` and
        ``blocked`` (``"0"``/``"1"`` per cell, row by row from ``y0`` up).
    """
    scenario = study.scenario
    goal = np.asarray(study.protocol.goal, dtype=float)
    start = scenario.start_position
    low = np.minimum(start[:2], goal[:2]) - 1.0
    high = np.maximum(start[:2], goal[:2]) + 1.0
    size = float(np.max(high - low))
    centre = (low + high) / 2.0
    corner = centre - size / 2.0
    steps = corner[:, None] + (np.arange(cells) + 0.5) * size / cells
    xs, ys = np.meshgrid(steps[0], steps[1])
    points = np.tile(goal, (cells * cells, 1))
    points[:, 0], points[:, 1] = xs.ravel(), ys.ravel()
    blocked = np.min(barrier_values(scenario.barriers, points), axis=-1) < 0.0
    return {
        "x0": float(corner[0]),
        "y0": float(corner[1]),
        "size": size,
        "cells": cells,
        "blocked": "".join("1" if b else "0" for b in blocked),
    }


class _Resting:
    """The device output between trials: no force."""

    def __init__(self, dim: int) -> None:
        self.force_n = np.zeros(dim)


class StudyInput:
    """The participant's input across their trials, and the session flying now.

    A device feed (:func:`~safeteleop.apps.ros.output_stage.feed_live_session`) is given
    this in place of one session: its displacements go to :attr:`input`, which every
    trial's session reads; its force is that trial's device output, and between trials
    zero, sent every :data:`REST_PERIOD_S` (the force of the trial just ended is not left
    on the device).

    Parameters
    ----------
    dim : int
        Displacement dimension.
    """

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self.input = InputChannel(dim)
        self.stop_event = threading.Event()
        #: Set by a device feed: called after every servo tick of a trial.
        self.on_servo: Any = None
        #: The trial flying now (None between trials).
        self.session: LiveSession | None = None
        self._resting = _Resting(dim)
        threading.Thread(target=self._rest, daemon=True, name="study-rest").start()

    def _rest(self) -> None:
        """Send the device zero force while no trial flies."""
        while not self.stop_event.wait(REST_PERIOD_S):
            on_servo = self.on_servo
            if self.session is None and on_servo is not None:
                on_servo(self._resting.force_n)

    @property
    def output(self) -> Any:
        """The flying trial's device output (zero force between trials)."""
        session = self.session
        return self._resting if session is None else session.output

    def request(self, **requests: Any) -> None:
        """Pass a re-arm (a device's button) to the flying trial."""
        session = self.session
        if session is not None:
            session.request(**requests)


class StudyPage(GatedPage):
    """The participant's page and its WebSocket (see the module docstring).

    Parameters
    ----------
    study : Study
        The study.
    participant : str
        Whose steps it shows.
    shared : StudyInput
        Where the page's keys and stick go (with ``--input keyboard`` or ``gamepad``).
    source : str
        The study's input.
    host : str
        Interface to bind.
    port : int
        Port (0: any free one).
    """

    def __init__(
        self,
        study: Study,
        participant: str,
        shared: StudyInput,
        source: str,
        host: str = "127.0.0.1",
        port: int = 0,
    ) -> None:
        self.shared = shared
        self.source = source
        protocol = study.protocol
        setup = {
            "participant": participant,
            "reach": (study.scenario.device.workspace(shared.dim) * 0.7).tolist(),
            "map": obstacle_map(study),
            "start": study.scenario.start_position.tolist(),
            "goal": [float(x) for x in protocol.goal],
            "goal_radius_m": protocol.goal_radius_m,
            "subscales": list(SUBSCALES),
            "pairs": [list(pair) for pair in PAIRS] if protocol.tlx_weights else [],
            "keys": source in SOURCES,
        }
        template = (resources.files("safeteleop.apps.live") / "web" / "study.html").read_text()
        self.page = template.replace("__SETUP__", json.dumps(setup))
        self._lock = threading.Lock()
        self.state: dict[str, Any] = {"phase": "welcome", "version": 0}
        self.live: dict[str, Any] = {}
        self.started = threading.Event()
        self.answers: queue.Queue[Any] = queue.Queue()
        self._serve_at(host, port)

    def show(self, phase: str, **details: Any) -> None:
        """Put the page in ``phase`` with its ``details`` (the page redraws on a new version)."""
        with self._lock:
            self.state = {"phase": phase, "version": self.state["version"] + 1, **details}
        if phase in ("welcome", "ready"):
            self.started.clear()

    def body(self, route: str) -> tuple[str, str] | None:
        """Return the page (``""``) or its state (``"state"``, what the socket sends)."""
        if route == "":
            return self.page, "text/html; charset=utf-8"
        if route == "state":
            return strict_json(self.feedback()), "application/json"
        return None

    def feedback(self) -> dict[str, Any]:
        """Return the phase, its details and (while a trial flies) the UAV's state."""
        with self._lock:
            return {**self.state, "live": self.live}

    def receive(self, message: str | bytes) -> None:
        """Act on one message of the page: start, an answer, a re-arm or a displacement."""
        try:
            data = json.loads(message)
        except (ValueError, RecursionError):
            return
        if isinstance(data, dict) and data.get("start") is True:
            if self.state["phase"] in ("welcome", "ready"):
                self.started.set()
            return
        if isinstance(data, dict) and "tlx" in data:
            if self.state["phase"] == "questionnaire":
                self.answers.put(data["tlx"])
            return
        kind, value = read_message(message, self.shared.dim)
        if kind == "arm":
            self.shared.request(arm=True)
        elif kind in SOURCES and self.source in SOURCES:
            self.shared.input.update(value, kind)

    def close(self) -> None:
        """Stop serving."""
        self.server.shutdown()


def _wait(event: threading.Event, stop: threading.Event) -> None:
    while not event.wait(timeout=0.1):
        if stop.is_set():
            raise KeyboardInterrupt


def _answer(page: StudyPage, step: Step, weighted: bool) -> dict[str, Any]:
    """Wait for the block's NASA-TLX from the page; a refused one is shown and asked again."""
    while True:
        try:
            answer = page.answers.get(timeout=0.1)
        except queue.Empty:
            continue
        try:
            if not isinstance(answer, dict) or answer.get("position") != step.slot.position:
                raise ValueError("NASA-TLX: the answer is not this block's")
            scores = answer.get("scores")
            choices = answer.get("choices")
            if not isinstance(scores, dict):
                raise ValueError("NASA-TLX: the ratings are missing")
            if weighted and not (isinstance(choices, list) and len(choices) == len(PAIRS)):
                raise ValueError(f"NASA-TLX weights: choose one of each of the {len(PAIRS)} pairs")
            return scored(scores, choices if weighted else None)
        except ValueError as error:
            page.show("questionnaire", position=step.slot.position, error=str(error))


class LiveStudy:
    """A participant's remaining steps, flown by a person through :class:`StudyPage`.

    Parameters
    ----------
    study : Study
        The study.
    participant : str
        An ID of the schedule.
    source : str
        One of :data:`LIVE_INPUTS`.
    plant : str
        ``point`` or ``mujoco``.
    host, port
        Where the page is served.
    """

    def __init__(
        self,
        study: Study,
        participant: str,
        source: str,
        plant: str = "point",
        host: str = "127.0.0.1",
        port: int = 0,
    ) -> None:
        if source not in LIVE_INPUTS:
            raise ValueError(f"input must be one of {list(LIVE_INPUTS)}, got {source!r}")
        self.study = study
        self.participant = participant
        self.left = remaining(study, participant)
        self.source = source
        self.plant = plant
        self.shared = StudyInput(study.scenario.dim)
        self.page = StudyPage(study, participant, self.shared, source, host, port)
        self.url = self.page.url
        self.stop_event = threading.Event()
        #: Rows written so far.
        self.written = 0

    def run(self) -> int:
        """Run the remaining steps in order; return the rows written."""
        protocol = self.study.protocol
        total = len(self.left)
        page = self.page
        page.show("welcome", text=protocol.instructions["welcome"], steps=total)
        _wait(page.started, self.stop_event)
        blocks = len(self.study.sequence(self.participant))
        for index, step in enumerate(self.left, 1):
            where = {"block": step.slot.position, "blocks": blocks, "step": index, "steps": total}
            if step.questionnaire:
                page.show("questionnaire", position=step.slot.position, **where)
                scores = _answer(page, step, protocol.tlx_weights)
                record(self.study, step, scores, "page")
            else:
                self._trial(step, where)
            self.written += 1
        page.show("done", text="Thank you: you have finished.")
        return self.written

    def _trial(self, step: Step, where: dict[str, Any]) -> None:
        study, protocol, page = self.study, self.study.protocol, self.page
        count = protocol.practice if step.practice else protocol.trials
        label = f"{'Practice' if step.practice else 'Trial'} {step.trial} of {count}"
        page.show("ready", label=label, text=protocol.instructions["trial"], **where)
        _wait(page.started, self.stop_event)
        path = new_log(study, step)
        condition = protocol.condition(study.scenario, step.slot.condition)
        session = LiveSession(
            study.scenario,
            self.plant,
            condition,
            self.source,
            path,
            metadata=trial_metadata(study, step, self.source),
        )
        session.input = self.shared.input
        servo = session.device.servo_period
        trace = TrialTrace(protocol, session.dim, int(protocol.duration_s / servo) + 16)
        shared = self.shared
        metrics: dict[str, Any] = {}

        def on_servo(force: np.ndarray) -> None:
            contact = bool(getattr(session.plant, "in_contact", False))
            trace.record(session.t + servo, session.plant.position, force, contact)
            if shared.on_servo is not None:
                shared.on_servo(force)

        def on_finish(recorder: Any) -> None:
            metrics.update(trial_metrics(trace, protocol, session.scenario))
            recorder.summary["trial"] = dict(metrics)

        session.on_servo, session.on_finish = on_servo, on_finish
        session.warm(condition)
        page.show("countdown", seconds=protocol.countdown_s, label=label, **where)
        ends = time.monotonic() + protocol.countdown_s
        while time.monotonic() < ends:
            if self.stop_event.wait(timeout=0.05):
                raise KeyboardInterrupt
        finished = threading.Event()

        def fly() -> None:
            try:
                session.run(duration=protocol.duration_s)
            finally:
                finished.set()

        page.show("flying", label=label, seconds=protocol.duration_s, **where)
        shared.session = session
        threading.Thread(target=fly, daemon=True, name="trial").start()
        try:
            while not finished.wait(timeout=0.02):
                if trace.held is not None:
                    session.stop()
                self._show_live(session)
        finally:
            session.stop()
            finished.wait(timeout=30)
            shared.session = None
            page.live = {}
        if not metrics:  # the loop failed before its log was finished (it said why)
            raise RuntimeError(f"the trial's loop failed: {path} has no metrics")
        record(study, step, metrics, self.source, path)
        page.show("result", label=label, **where, **_outcome(metrics))
        time.sleep(RESULT_S)

    def _show_live(self, session: LiveSession) -> None:
        status = session.status()
        self.page.live = {
            key: status[key]
            for key in ("t", "p", "F", "force_n", "fault", "armed", "colliding")
            if key in status
        }

    def close(self) -> None:
        """Stop the page and the input (the flying trial's log is finished first)."""
        self.stop_event.set()
        self.shared.stop_event.set()
        self.page.close()


def _outcome(metrics: dict[str, Any]) -> dict[str, Any]:
    """Return what the page says of a trial: reached (and when), collided."""
    return {
        "completed": bool(metrics["completed"]),
        "completion_s": float(metrics["completion_s"]) if metrics["completed"] else None,
        "collided": bool(metrics["collided"]),
    }
