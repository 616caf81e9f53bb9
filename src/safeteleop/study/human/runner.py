"""Running a participant's trials in schedule order, resumably.

A participant's session is their schedule's blocks in order; each block is the
condition's practice trials, its measured trials, then the NASA-TLX form. What is done
is read from the data files themselves (a trial is done when its row is in
``trials.csv``, a questionnaire when its row is in ``responses.csv``), so a rerun of a
finished participant flies nothing and writes nothing, and a session cut at any moment
resumes at the first trial without a row. A trial's log is written before its row; a
log found without a row (the session was cut between the two) is kept, renamed
``….interrupted-N.mcap``, and the trial is flown again.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safeteleop.config.scenario import Scenario
from safeteleop.study.human.design import Slot
from safeteleop.study.human.protocol import (
    PROTOCOL,
    SCHEDULE,
    Protocol,
    parse_protocol,
    read_schedule,
)
from safeteleop.study.human.tables import (
    RESPONSE_COLUMNS,
    RESPONSES,
    TRIAL_COLUMNS,
    TRIALS,
    AppendOnlyTable,
)
from safeteleop.study.human.tlx import scored
from safeteleop.study.human.trial import SimulatedParticipant, fly_simulated
from safeteleop.study.reproduce import slug

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class Study:
    """A study folder: its protocol, schedule and data tables.

    Attributes
    ----------
    root : pathlib.Path
        The folder.
    protocol : Protocol
        ``protocol.toml``.
    slots : list of Slot
        ``schedule.csv``.
    scenario : Scenario
        The protocol's scenario.
    """

    root: Path
    protocol: Protocol
    slots: list[Slot]
    scenario: Scenario

    @classmethod
    def open(cls, root: Path) -> Study:
        """Read the study in ``root`` (made by ``safeteleop study init``).

        Parameters
        ----------
        root : pathlib.Path
            The folder.

        Returns
        -------
        Study
            The study.

        Raises
        ------
        FileNotFoundError
            If ``root`` holds no study.
        ValueError
            If the schedule names a condition the protocol does not.
        """
        for name in (PROTOCOL, SCHEDULE):
            if not (root / name).is_file():
                raise FileNotFoundError(
                    f"{root} holds no study ({name} is missing): "
                    "make one with `safeteleop study init`"
                )
        protocol = parse_protocol(root / PROTOCOL)
        slots = read_schedule(root / SCHEDULE)
        unknown = sorted({s.condition for s in slots} - set(protocol.conditions))
        if unknown:
            raise ValueError(f"{root / SCHEDULE}: conditions {unknown} are not the protocol's")
        scenario = protocol.load_scenario(root)
        for label in protocol.conditions:
            protocol.condition(scenario, label)
        if len(protocol.goal) != scenario.dim:
            raise ValueError(
                f"{root / PROTOCOL}: field 'trial.goal': expected {scenario.dim} "
                f"numbers (the scenario is {scenario.dim}-D), got {list(protocol.goal)}"
            )
        return cls(root, protocol, slots, scenario)

    @property
    def participants(self) -> list[str]:
        """The schedule's participants, in order."""
        return list(dict.fromkeys(slot.participant for slot in self.slots))

    def sequence(self, participant: str) -> list[Slot]:
        """Return ``participant``'s blocks in order (an error naming the known IDs)."""
        blocks = sorted(
            (s for s in self.slots if s.participant == participant), key=lambda s: s.position
        )
        if not blocks:
            known = self.participants
            shown = ", ".join(known[:8]) + (" …" if len(known) > 8 else "")
            raise ValueError(
                f"participant {participant!r} is not in {self.root / SCHEDULE} (it has {shown})"
            )
        return blocks

    @property
    def trials(self) -> AppendOnlyTable:
        """``trials.csv``."""
        return AppendOnlyTable(self.root / TRIALS, TRIAL_COLUMNS)

    @property
    def responses(self) -> AppendOnlyTable:
        """``responses.csv``."""
        return AppendOnlyTable(self.root / RESPONSES, RESPONSE_COLUMNS)


@dataclass(frozen=True)
class Step:
    """One thing a participant does: a trial (``trial`` ≥ 1) or the block's questionnaire.

    Attributes
    ----------
    slot : Slot
        The block.
    trial : int
        The trial's number among the block's practice or measured trials; 0 for the
        questionnaire.
    practice : bool
        A practice trial.
    """

    slot: Slot
    trial: int
    practice: bool = False

    @property
    def questionnaire(self) -> bool:
        """Whether this is the block's NASA-TLX."""
        return self.trial == 0


def steps(study: Study, participant: str) -> Iterator[Step]:
    """Yield ``participant``'s steps in order: per block, practice, trials, questionnaire."""
    for slot in study.sequence(participant):
        yield from (Step(slot, i, True) for i in range(1, study.protocol.practice + 1))
        yield from (Step(slot, i) for i in range(1, study.protocol.trials + 1))
        yield Step(slot, 0)


def remaining(study: Study, participant: str) -> list[Step]:
    """Return the steps of ``participant`` without a row yet, in order."""
    trials = {
        (r["position"], r["trial"], r["practice"])
        for r in study.trials.rows()
        if r["participant"] == participant
    }
    answered = {r["position"] for r in study.responses.rows() if r["participant"] == participant}
    left = []
    for step in steps(study, participant):
        position = str(step.slot.position)
        if step.questionnaire:
            done = position in answered
        else:
            done = (position, str(step.trial), "true" if step.practice else "false") in trials
        if not done:
            left.append(step)
    return left


def log_path(study: Study, step: Step) -> Path:
    """Return the trial's log: ``trials/<participant>/<position>-<condition>-<kind><n>.mcap``."""
    kind = "practice" if step.practice else "trial"
    name = f"{step.slot.position:02d}-{slug(step.slot.condition)}-{kind}{step.trial}.mcap"
    return study.root / "trials" / step.slot.participant / name


def keep_interrupted(path: Path) -> None:
    """Move a trial's log without a row out of the way, under a name of its own.

    Parameters
    ----------
    path : pathlib.Path
        The trial's log (:func:`log_path`); nothing happens if it does not exist.
    """
    if not path.exists():
        return
    n = 1
    while (kept := path.with_name(f"{path.stem}.interrupted-{n}.mcap")).exists():
        n += 1
    path.rename(kept)
    LOG.warning("%s had no row in trials.csv (the session was cut): kept as %s", path, kept.name)


def trial_metadata(study: Study, step: Step, source: str) -> dict[str, str]:
    """Return the log metadata of a trial flown with input ``source``.

    Parameters
    ----------
    study : Study
        The study.
    step : Step
        The trial.
    source : str
        Who flew it (``simulated``, ``keyboard`` …).

    Returns
    -------
    dict
        ``evaluation`` (``study_trial``), participant, condition, position, trial,
        practice, input, scenario, study_seed.
    """
    return {
        "evaluation": "study_trial",
        "participant": step.slot.participant,
        "condition": step.slot.condition,
        "position": str(step.slot.position),
        "trial": str(step.trial),
        "practice": str(step.practice).lower(),
        "input": source,
        "scenario": study.scenario.name,
        "study_seed": str(study.protocol.seed),
    }


def record(
    study: Study, step: Step, values: dict[str, Any], source: str, path: Path | None = None
) -> dict[str, Any]:
    """Append a step's row: a trial's to ``trials.csv``, a questionnaire's to ``responses.csv``.

    A trial's log is written before its row (a log without a row is a cut trial).

    Parameters
    ----------
    study : Study
        The study.
    step : Step
        The trial or the block's questionnaire.
    values : dict
        A trial's :func:`~safeteleop.study.human.trial.trial_metrics`, or the
        questionnaire's :func:`~safeteleop.study.human.tlx.scored`.
    source : str
        Who flew or answered it (``simulated``, ``keyboard`` …, ``page``).
    path : pathlib.Path, optional
        A trial's log.

    Returns
    -------
    dict
        The row.
    """
    row: dict[str, Any] = {
        "participant": step.slot.participant,
        "condition": step.slot.condition,
        "position": step.slot.position,
    }
    if step.questionnaire:
        row.update(values, source=source)
        study.responses.append(row)
        return row
    assert path is not None, "a trial's row names its log"
    row.update(trial=step.trial, practice=step.practice, **values, input=source)
    row["mcap"] = path.relative_to(study.root).as_posix()
    study.trials.append(row)
    return row


def new_log(study: Study, step: Step) -> Path:
    """Return the trial's log path, its folder made, a log there without a row kept aside.

    Parameters
    ----------
    study : Study
        The study.
    step : Step
        The trial.

    Returns
    -------
    pathlib.Path
        :func:`log_path`, free to write.
    """
    path = log_path(study, step)
    path.parent.mkdir(parents=True, exist_ok=True)
    keep_interrupted(path)
    return path


def block_metrics(study: Study, slot: Slot) -> list[dict[str, Any]]:
    """Return the metrics of the block's measured trials, read back from ``trials.csv``."""
    return [
        {
            "force_rms_n": float(r["force_rms_n"]),
            "collided": r["collided"] == "true",
            "completed": r["completed"] == "true",
        }
        for r in study.trials.rows()
        if r["participant"] == slot.participant
        and r["position"] == str(slot.position)
        and r["practice"] == "false"
    ]


def run_participant(
    study: Study,
    participant: str,
    *,
    on_step: Callable[[Step, dict[str, Any]], None] | None = None,
) -> int:
    """Run ``participant``'s remaining steps with a simulated participant in their place.

    Parameters
    ----------
    study : Study
        The study.
    participant : str
        An ID of the schedule.
    on_step : callable, optional
        Called after each step with the step and the row it wrote.

    Returns
    -------
    int
        How many rows were written (0: the participant had finished).

    Raises
    ------
    ValueError
        If ``participant`` is not in the schedule.
    """
    left = remaining(study, participant)
    if not left:
        return 0
    protocol, scenario = study.protocol, study.scenario
    person = SimulatedParticipant.draw(participant, protocol, scenario)
    for step in left:
        slot = step.slot
        if step.questionnaire:
            ratings = person.respond(
                block_metrics(study, slot), slot.position, scenario.device.peak_force_n
            )
            row = record(study, step, scored(ratings), "simulated")
        else:
            path = new_log(study, step)
            metrics = fly_simulated(
                person,
                protocol,
                scenario,
                protocol.condition(scenario, slot.condition),
                (slot.position, step.trial, step.practice),
                path,
                trial_metadata(study, step, "simulated"),
            )
            row = record(study, step, metrics, "simulated", path)
        if on_step is not None:
            on_step(step, row)
    return len(left)
