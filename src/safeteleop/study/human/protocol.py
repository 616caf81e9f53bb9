"""A study's protocol (``protocol.toml``) and schedule (``schedule.csv``) on disk.

``safeteleop study init DIR`` writes both (:func:`init_study`); the protocol is the
experimenter's to edit before the first participant (instructions, the trial's goal, the
time limit), and is parsed — never evaluated — with the same field-naming errors as a
scenario. The schedule is the Williams design of :mod:`~safeteleop.study.human.design`,
one row per participant and position: ``participant,position,condition``.

A trial: the UAV starts at the scenario's start; the participant flies it into the goal
ball (``goal``, ``goal_radius_m``) and holds it there for ``hold_s``, within
``duration_s``. Each condition's block is ``practice`` practice trials, then ``trials``
measured trials, then the NASA-TLX form.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safeteleop.config.laws import Condition
from safeteleop.config.scenario import PAPER_WALL, Scenario, load_scenario
from safeteleop.config.toml import ScenarioError, Table, read_toml
from safeteleop.study.human.design import Slot, schedule

PROTOCOL = "protocol.toml"
SCHEDULE = "schedule.csv"
SCHEDULE_COLUMNS = ("participant", "position", "condition")

#: What the page shows; the experimenter edits these in ``protocol.toml``.
INSTRUCTIONS = {
    "welcome": (
        "You will fly a drone towards a wall with the haptic stylus. The stylus pushes "
        "back when the drone comes near the wall. Each block starts with practice trials."
    ),
    "trial": (
        "Fly the drone into the green goal and hold it there until the goal is reached. "
        "Do not touch the wall."
    ),
    "questionnaire": "Rate the block you have just flown (NASA-TLX).",
}


@dataclass(frozen=True)
class Protocol:
    """A study's protocol (see the module docstring).

    Attributes
    ----------
    scenario : str
        A shipped scenario's name or a scenario file's path.
    seed : int
        Seeds the schedule and the simulated participants.
    participants : int
        How many the schedule holds.
    conditions : tuple of str
        Condition labels of the scenario, in the order given.
    trials, practice : int
        Measured and practice trials per condition.
    duration_s : float
        A trial's time limit, s.
    goal : tuple of float
        Centre of the goal ball, m (the scenario's coordinates).
    goal_radius_m, hold_s, countdown_s : float
        Goal radius (m), how long to hold inside it (s), the countdown before a trial (s).
    tlx_weights : bool
        Also ask the 15 pairwise comparisons of the weighted TLX.
    instructions : dict
        The page's texts (:data:`INSTRUCTIONS`).
    """

    scenario: str
    seed: int
    participants: int
    conditions: tuple[str, ...]
    trials: int = 3
    practice: int = 1
    duration_s: float = 15.0
    goal: tuple[float, ...] = (0.0, 3.6)
    goal_radius_m: float = 0.2
    hold_s: float = 1.0
    countdown_s: float = 3.0
    tlx_weights: bool = False
    instructions: dict[str, str] = field(default_factory=lambda: dict(INSTRUCTIONS))

    def load_scenario(self, root: Path) -> Scenario:
        """Return the protocol's scenario (a relative path is read from ``root``)."""
        if self.scenario == PAPER_WALL:
            return load_scenario()
        path = Path(self.scenario)
        return load_scenario(path if path.is_absolute() else root / path)

    def condition(self, scenario: Scenario, label: str) -> Condition:
        """Return the scenario's condition ``label`` (an error naming the protocol's list)."""
        try:
            return scenario.condition(label)
        except KeyError:
            known = [c.label for c in scenario.conditions]
            raise ScenarioError(
                f"{PROTOCOL}: condition {label!r} is not one of the scenario's: {known}"
            ) from None

    def to_toml(self) -> str:
        """Return the protocol as the text of ``protocol.toml``."""

        def value(v: object) -> str:
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, str | int | float):
                return json.dumps(v)
            return "[" + ", ".join(value(x) for x in v) + "]"  # type: ignore[attr-defined]

        lines = [
            "# A safeteleop study (`safeteleop study init`): edit before the first participant.",
            "[study]",
            f"scenario = {value(self.scenario)}",
            f"seed = {self.seed}",
            f"participants = {self.participants}",
            f"conditions = {value(list(self.conditions))}",
            f"practice = {self.practice}      # practice trials per condition, before its trials",
            f"trials = {self.trials}        # measured trials per condition",
            "",
            "[trial]",
            f"duration_s = {value(self.duration_s)}   # time limit",
            f"goal = {value([float(x) for x in self.goal])}   # centre of the goal, m",
            f"goal_radius_m = {value(self.goal_radius_m)}",
            f"hold_s = {value(self.hold_s)}   # inside the goal this long to complete it",
            f"countdown_s = {value(self.countdown_s)}",
            "",
            "[questionnaire]",
            "tlx = true   # NASA-TLX after each condition's block",
            f"tlx_weights = {value(self.tlx_weights)}   # the 15 pairwise comparisons too",
            "",
            "[instructions]",
            *(f"{key} = {value(text)}" for key, text in self.instructions.items()),
            "",
        ]
        return "\n".join(lines)


def parse_protocol(source: Path) -> Protocol:
    """Read ``protocol.toml`` (parsed, checked field by field, unknown fields refused).

    Parameters
    ----------
    source : pathlib.Path
        The file.

    Returns
    -------
    Protocol
        The protocol.

    Raises
    ------
    ScenarioError
        Naming the file and the field.
    """
    top = Table(read_toml(source), "", source)
    study = top.table("study")
    trial = top.table("trial")
    questionnaire = top.table("questionnaire")
    texts = top.table("instructions")
    assert study is not None and trial is not None  # required tables
    conditions = study.raw("conditions", expected="a list of condition labels")
    if (
        not isinstance(conditions, list)
        or len(conditions) < 2
        or not all(isinstance(c, str) for c in conditions)
        or len(set(conditions)) != len(conditions)
    ):
        study.fail("study.conditions", "a list of at least 2 different labels", conditions)

    def count(table: Table, key: str, minimum: int) -> int:
        number = table.number(key, minimum=minimum, maximum=10_000)
        if number != int(number):
            table.fail(table.where(key), "a whole number", number)
        return int(number)

    instructions = dict(INSTRUCTIONS)
    if texts is not None:
        for key in list(texts.data):
            instructions[key] = texts.string(key)
    tlx_weights = False
    if questionnaire is not None:
        questionnaire.boolean("tlx", True)
        tlx_weights = questionnaire.boolean("tlx_weights", False)
        questionnaire.finish()
    protocol = Protocol(
        scenario=study.string("scenario"),
        seed=count(study, "seed", 0),
        participants=count(study, "participants", 1),
        conditions=tuple(conditions),
        trials=count(study, "trials", 1),
        practice=count(study, "practice", 0),
        duration_s=trial.number("duration_s", minimum=1.0, maximum=600.0),
        goal=tuple(float(x) for x in trial.vector("goal")),
        goal_radius_m=trial.number("goal_radius_m", minimum=0.0, strict=True, maximum=100.0),
        hold_s=trial.number("hold_s", minimum=0.0, maximum=60.0),
        countdown_s=trial.number("countdown_s", 3.0, minimum=0.0, maximum=60.0),
        tlx_weights=tlx_weights,
        instructions=instructions,
    )
    for table in (study, trial, top):
        table.finish()
    if protocol.hold_s >= protocol.duration_s:
        trial.fail("trial.hold_s", "less than trial.duration_s", protocol.hold_s)
    return protocol


def default_conditions(scenario: Scenario) -> tuple[str, ...]:
    """Return the conditions of ``scenario`` as its file writes them: each law once.

    A scenario expands every law over its energy rates and authorities; a study compares
    the laws themselves, so it takes each law under the first authority and, for the laws
    that have one, the first energy rate.
    """
    authority = scenario.authorities[0]
    rates = [getattr(c.law, "energy_rate", None) for c in scenario.conditions]
    first_rate = next((rate for rate in rates if rate is not None), None)
    return tuple(
        c.label
        for c in scenario.conditions
        if c.law.authority == authority and getattr(c.law, "energy_rate", first_rate) == first_rate
    )


#: How far in front of the nearest obstacle the default goal lies, m (inside the CBF's
#: warning zone on the paper's wall, so that the laws' forces are felt on the way).
GOAL_CLEARANCE_M = 0.4


def default_goal(scenario: Scenario) -> tuple[float, ...]:
    """Return the goal in front of the obstacle nearest to the start, on the way to it.

    The point :data:`GOAL_CLEARANCE_M` short of the nearest barrier along its gradient at
    the start: for the paper's wall (start at the origin, wall at y = 4) it is (0, 3.6).

    Parameters
    ----------
    scenario : Scenario
        Start and obstacles (grown by the airframe).

    Returns
    -------
    tuple of float
        The goal, m.
    """
    start = scenario.start_position
    values = [float(b.value(start)) for b in scenario.barriers]
    nearest = scenario.barriers[int(np.argmin(values))]
    gradient = np.asarray(nearest.gradient(start), dtype=float)
    towards = -gradient / np.linalg.norm(gradient)
    goal = start + towards * max(min(values) - GOAL_CLEARANCE_M, 0.0) / np.linalg.norm(gradient)
    return tuple(round(float(x), 6) for x in goal)


def write_schedule(path: Path, slots: Sequence[Slot]) -> None:
    """Write ``schedule.csv``: one row per participant and position."""
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(SCHEDULE_COLUMNS)
        for slot in slots:
            writer.writerow((slot.participant, slot.position, slot.condition))


def read_schedule(path: Path) -> list[Slot]:
    """Read ``schedule.csv`` (its columns checked).

    Parameters
    ----------
    path : pathlib.Path
        The file.

    Returns
    -------
    list of Slot
        The rows, in file order.

    Raises
    ------
    ValueError
        If the header or a row is not what :func:`write_schedule` writes.
    """
    with path.open(newline="") as stream:
        rows = list(csv.reader(stream))
    if not rows or tuple(rows[0]) != SCHEDULE_COLUMNS:
        raise ValueError(f"{path}: expected the header {','.join(SCHEDULE_COLUMNS)}")
    slots = []
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != 3 or not row[1].isdigit():
            raise ValueError(f"{path}: line {number}: expected participant,position,condition")
        slots.append(Slot(row[0], int(row[1]), row[2]))
    return slots


def init_study(
    root: Path,
    *,
    participants: int,
    trials: int = 3,
    practice: int = 1,
    conditions: Sequence[str] | None = None,
    scenario: str = PAPER_WALL,
    seed: int = 0,
    force: bool = False,
) -> Protocol:
    """Write a new study's ``protocol.toml`` and Williams-ordered ``schedule.csv``.

    Parameters
    ----------
    root : pathlib.Path
        The study's folder (made if missing).
    participants, trials, practice : int
        Participants in the schedule; measured and practice trials per condition.
    conditions : sequence of str, optional
        Condition labels of the scenario (default :func:`default_conditions`).
    scenario : str
        A shipped scenario's name or a scenario file's path.
    seed : int
        Seeds the schedule and the simulated participants.
    force : bool
        Write over an existing study (its data files are left as they are).

    Returns
    -------
    Protocol
        What was written.

    Raises
    ------
    FileExistsError
        If ``root`` already holds a study and ``force`` is not set.
    ValueError
        If a condition is not the scenario's, or a count is out of range.
    """
    if not force and any((root / name).exists() for name in (PROTOCOL, SCHEDULE)):
        raise FileExistsError(f"{root} already holds a study: use --force to write over it")
    for name, number, minimum in (
        ("participants", participants, 1),
        ("trials", trials, 1),
        ("practice", practice, 0),
    ):
        if isinstance(number, bool) or not isinstance(number, int) or number < minimum:
            raise ValueError(f"{name} must be a whole number >= {minimum}, got {number!r}")
    if scenario != PAPER_WALL:
        scenario = str(Path(scenario).resolve())  # the study is run from anywhere
    protocol = Protocol(scenario, seed, participants, (), trials, practice)
    loaded = protocol.load_scenario(root)
    labels = tuple(conditions) if conditions else default_conditions(loaded)
    for label in labels:
        protocol.condition(loaded, label)
    protocol = Protocol(
        scenario, seed, participants, labels, trials, practice, goal=default_goal(loaded)
    )
    slots = schedule(labels, participants, seed)  # refuses repeated labels
    root.mkdir(parents=True, exist_ok=True)
    (root / PROTOCOL).write_text(protocol.to_toml())
    write_schedule(root / SCHEDULE, slots)
    return protocol
