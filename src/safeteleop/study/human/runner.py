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


def _keep_interrupted(path: Path) -> None:
    """Move a log without a row out of the way, under a name of its own."""
    if not path.exists():
        return
    n = 1
    while (kept := path.with_name(f"{path.stem}.interrupted-{n}.mcap")).exists():
        n += 1
    path.rename(kept)
    LOG.warning("%s had no row in trials.csv (the session was cut): kept as %s", path, kept.name)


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
    written = 0
    for step in left:
        slot = step.slot
        if step.questionnaire:
            block = [
                r
                for r in study.trials.rows()
                if r["participant"] == participant
                and r["position"] == str(slot.position)
                and r["practice"] == "false"
            ]
            block_metrics = [
                {
                    "force_rms_n": float(r["force_rms_n"]),
                    "collided": r["collided"] == "true",
                    "completed": r["completed"] == "true",
                }
                for r in block
            ]
            ratings = person.respond(block_metrics, slot.position, scenario.device.peak_force_n)
            row = {
                "participant": participant,
                "condition": slot.condition,
                "position": slot.position,
                **scored(ratings),
                "source": "simulated",
            }
            study.responses.append(row)
        else:
            path = log_path(study, step)
            path.parent.mkdir(parents=True, exist_ok=True)
            _keep_interrupted(path)
            metadata = {
                "evaluation": "study_trial",
                "participant": participant,
                "condition": slot.condition,
                "position": str(slot.position),
                "trial": str(step.trial),
                "practice": str(step.practice).lower(),
                "input": "simulated",
                "scenario": scenario.name,
                "study_seed": str(protocol.seed),
            }
            metrics = fly_simulated(
                person,
                protocol,
                scenario,
                protocol.condition(scenario, slot.condition),
                (slot.position, step.trial, step.practice),
                path,
                metadata,
            )
            row = {
                "participant": participant,
                "condition": slot.condition,
                "position": slot.position,
                "trial": step.trial,
                "practice": step.practice,
                **metrics,
                "input": "simulated",
                "mcap": path.relative_to(study.root).as_posix(),
            }
            study.trials.append(row)
        written += 1
        if on_step is not None:
            on_step(step, row)
    return written
