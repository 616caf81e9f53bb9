"""One trial: its metrics, and the simulated participants who fly it in place of people.

A trial's metrics (:func:`trial_metrics`), the same for a person and a simulated
participant, are read from the servo-rate record (1 kHz) up to the trial's end, which is
when the goal was met or, if it never was, the time limit:

- ``min_clearance_m``: the smallest barrier value (the airframe grown into the
  obstacles, so below 0 the airframe touched one), m;
- ``collided``: it went below 0, or the plant reported contact;
- ``completion_s``: when the UAV had stayed ``hold_s`` inside the goal ball (empty if
  never);
- ``force_rms_n``: the RMS of the device force's magnitude, N.

A simulated participant (:class:`SimulatedParticipant`) is one operator of the
population model (:func:`~safeteleop.loop.population.sample_population`: hand,
reaction), seeded by the study's seed and the participant's ID, with an approach speed
and an aiming error of their own. In each trial they plan a point-to-point move to where
they aim (the goal, missed by their aiming error), then one corrective move of what they
see they missed, and feel the force through their hand as the operator model does. The
device is the scenario's (the lab's); its force scale is not the participant's.
"""

from __future__ import annotations

import hashlib
import typing
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.laws import Condition
from safeteleop.config.scenario import Scenario
from safeteleop.io.recording import McapRecorder
from safeteleop.law.cbf.barriers import barrier_values
from safeteleop.loop.operator import IntentionPlan, OperatorModel
from safeteleop.loop.population import sample_population
from safeteleop.study.human.protocol import Protocol
from safeteleop.study.human.tlx import simulated_response
from safeteleop.study.reproduce import foxglove_scene

#: The ramp of a planned move, s (a minimum-jerk-like reach of about half a second).
RAMP_S = 0.6
#: Ranges the simulated participants' own traits are drawn from (uniform).
SPEED_M_S = (0.6, 1.3)
AIM_SD_M = (0.05, 0.35)
#: The share of a seen miss that the corrective move leaves.
CORRECTION_ERROR = 0.3


def participant_seed(seed: int, participant: str) -> int:
    """Return the seed of ``participant``'s simulated person in a study seeded ``seed``."""
    digest = hashlib.sha256(f"{seed}/{participant}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


@dataclass(frozen=True)
class SimulatedParticipant:
    """A simulated person: a hand of the population model and their own way of moving.

    Attributes
    ----------
    participant : str
        The ID they stand in for.
    hand : OperatorModel
        Hand and reaction.
    speed_m_s : float
        Peak speed of their planned moves, m/s.
    aim_sd_m : float
        Standard deviation of where they stop from where they aim, m.
    seed : int
        Their seed (:func:`participant_seed`).
    """

    participant: str
    hand: OperatorModel
    speed_m_s: float
    aim_sd_m: float
    seed: int

    @classmethod
    def draw(cls, participant: str, protocol: Protocol, scenario: Scenario) -> SimulatedParticipant:
        """Return the simulated person of ``participant`` in ``protocol``'s study."""
        seed = participant_seed(protocol.seed, participant)
        population = sample_population(1, seed, device=scenario.device, duration=1.0)
        rng = np.random.default_rng([seed, 1])
        return cls(
            participant,
            population.model(0),
            float(rng.uniform(*SPEED_M_S)),
            float(rng.uniform(*AIM_SD_M)),
            seed,
        )

    def respond(
        self, block: list[dict[str, Any]], position: int, peak_force_n: float
    ) -> dict[str, int]:
        """Return their NASA-TLX ratings of the block at ``position`` (its trials' metrics).

        Parameters
        ----------
        block : list of dict
            The block's measured trials' metrics.
        position : int
            The block's position.
        peak_force_n : float
            The device's peak force, N.

        Returns
        -------
        dict
            :func:`~safeteleop.study.human.tlx.simulated_response`.
        """
        return simulated_response(block, peak_force_n, (self.seed % 2**32, position))

    def intention(
        self, protocol: Protocol, scenario: Scenario, position: int, trial: int, practice: bool
    ) -> IntentionPlan:
        """Return the plan of one trial: a move to the aimed point, then one correction.

        Parameters
        ----------
        protocol : Protocol
            The goal and time limit.
        scenario : Scenario
            Start and device.
        position, trial : int
            The block's position and the trial's number in it (seed the trial).
        practice : bool
            A practice trial (seeded apart).

        Returns
        -------
        IntentionPlan
            The intended stylus displacement.
        """
        rng = np.random.default_rng([self.seed, position, trial, int(practice)])
        start = scenario.start_position
        towards = np.asarray(protocol.goal, dtype=float) - start
        distance = float(np.linalg.norm(towards))
        unit = towards / distance if distance > 0 else np.eye(start.size)[-1]
        miss = float(rng.normal(0.0, self.aim_sd_m))
        aimed = max(0.1, distance + miss)
        correction = -(aimed - distance) * (1.0 + float(rng.normal(0.0, CORRECTION_ERROR)))
        onset = 0.3 + float(rng.uniform(0.0, 0.3))  # the reaction to "go"
        look = 0.5 + float(rng.uniform(0.0, 0.5))  # seeing where it stopped
        times, speeds = _move([0.0, onset], [0.0, 0.0], aimed, self.speed_m_s)
        times, speeds = _move(
            [*times, times[-1] + look], [*speeds, 0.0], correction, self.speed_m_s
        )
        times.append(max(times[-1] + RAMP_S, protocol.duration_s))
        speeds.append(0.0)
        velocity = np.asarray(speeds)[:, None] * unit
        return IntentionPlan.from_velocity(times, velocity, scenario.device)


def _move(
    times: list[float], speeds: list[float], length: float, speed: float
) -> tuple[list[float], list[float]]:
    """Add the keyframes of a move of ``length`` m (signed): a ramp up, a cruise, a ramp down.

    Each smooth ramp covers ``peak · RAMP_S / 2``, so the move's length is
    ``peak · (cruise + RAMP_S)``; a short move never reaches full speed.
    """
    t0 = times[-1]
    peak = min(speed, abs(length) / RAMP_S)
    if peak < 1e-3:
        return times, speeds
    cruise = abs(length) / peak - RAMP_S
    signed = float(np.copysign(peak, length))
    if cruise < 1e-3:
        return [*times, t0 + RAMP_S, t0 + 2 * RAMP_S], [*speeds, signed, 0.0]
    return (
        [*times, t0 + RAMP_S, t0 + RAMP_S + cruise, t0 + 2 * RAMP_S + cruise],
        [*speeds, signed, signed, 0.0],
    )


class ServoRecord(typing.Protocol):
    """What :func:`trial_metrics` reads: the servo-rate record of a flown trial.

    A :class:`~safeteleop.loop.simulation.SimulationResult` (a simulated participant) or a
    :class:`TrialTrace` (a person, live).
    """

    @property
    def servo_t(self) -> np.ndarray:
        """Tick end times, s."""

    @property
    def servo_p(self) -> np.ndarray:
        """Positions, m."""

    @property
    def servo_force_n(self) -> np.ndarray:
        """Device forces, N."""

    @property
    def servo_contact(self) -> np.ndarray:
        """The plant's contact flags."""


class TrialTrace:
    """The servo-rate record of a live trial, and whether its goal has been held.

    The live loop calls :meth:`record` after every servo tick (O(1), into arrays grown
    by doubling); :attr:`held` is set the tick the UAV has stayed ``hold_s`` inside the
    goal, by the rule of :func:`completion_time`, so that the trial can end there.

    Parameters
    ----------
    protocol : Protocol
        The goal, its radius and hold.
    dim : int
        Position dimension.
    capacity : int
        Ticks to make room for at first.
    """

    def __init__(self, protocol: Protocol, dim: int, capacity: int = 1024) -> None:
        self._goal = np.asarray(protocol.goal, dtype=float)
        self._radius_sq = protocol.goal_radius_m**2
        self._hold = protocol.hold_s - 1e-9
        self._t = np.zeros(capacity)
        self._p = np.zeros((capacity, dim))
        self._force = np.zeros((capacity, dim))
        self._contact = np.zeros(capacity, dtype=bool)
        self.count = 0
        self._entered: float | None = None
        #: When the goal had been held (``None``: not yet), s.
        self.held: float | None = None

    def record(self, t: float, p: np.ndarray, force: np.ndarray, contact: bool) -> None:
        """Add one servo tick: its end time (s), position (m), device force (N), contact."""
        if self.count == self._t.shape[0]:
            self._t, self._p, self._force, self._contact = (
                np.concatenate([a, np.zeros_like(a)])
                for a in (self._t, self._p, self._force, self._contact)
            )
        i = self.count
        self._t[i], self._p[i], self._force[i], self._contact[i] = t, p, force, contact
        self.count = i + 1
        offset = p - self._goal
        if float(offset @ offset) > self._radius_sq:
            self._entered = None
            return
        if self._entered is None:
            self._entered = t
        if self.held is None and t - self._entered >= self._hold:
            self.held = t

    @property
    def servo_t(self) -> np.ndarray:
        """Tick end times, s."""
        return self._t[: self.count]

    @property
    def servo_p(self) -> np.ndarray:
        """Positions, m."""
        return self._p[: self.count]

    @property
    def servo_force_n(self) -> np.ndarray:
        """Device forces, N."""
        return self._force[: self.count]

    @property
    def servo_contact(self) -> np.ndarray:
        """The plant's contact flags."""
        return self._contact[: self.count]


def trial_metrics(run: ServoRecord, protocol: Protocol, scenario: Scenario) -> dict[str, Any]:
    """Return a trial's metrics (see the module docstring).

    Parameters
    ----------
    run : ServoRecord
        The flown trial (a simulation's result or a live trial's trace).
    protocol : Protocol
        The goal, its hold and the time limit.
    scenario : Scenario
        The obstacles (grown by the airframe).

    Returns
    -------
    dict
        ``collided``, ``min_clearance_m``, ``completion_s`` (NaN: not completed),
        ``completed``, ``force_rms_n``.
    """
    t = run.servo_t
    inside = (
        np.linalg.norm(run.servo_p - np.asarray(protocol.goal), axis=1) <= protocol.goal_radius_m
    )
    completion = completion_time(t, inside, protocol.hold_s)
    end = completion if np.isfinite(completion) else protocol.duration_s
    flown = t <= end + 1e-9
    heights = barrier_values(scenario.barriers, run.servo_p[flown])
    force = np.linalg.norm(run.servo_force_n[flown], axis=1)
    contact = run.servo_contact[flown] if run.servo_contact.size else np.zeros(0, dtype=bool)
    return {
        "collided": bool(np.any(heights < 0.0) or np.any(contact)),
        "min_clearance_m": float(np.min(heights)),
        "completion_s": completion,
        "completed": bool(np.isfinite(completion)),
        "force_rms_n": float(np.sqrt(np.mean(force * force))),
    }


def completion_time(t: np.ndarray, inside: np.ndarray, hold_s: float) -> float:
    """Return when ``inside`` had held for ``hold_s`` without a break (NaN: never).

    Parameters
    ----------
    t : numpy.ndarray
        Sample times (end of each tick), s, increasing.
    inside : numpy.ndarray
        Whether the UAV was inside the goal at each sample.
    hold_s : float
        How long it must stay, s.

    Returns
    -------
    float
        The time the hold was complete, s.
    """
    entered = None
    for time, here in zip(t, inside, strict=True):
        if not here:
            entered = None
            continue
        if entered is None:
            entered = time
        if time - entered >= hold_s - 1e-9:
            return float(time)
    return float("nan")


def fly_simulated(
    participant: SimulatedParticipant,
    protocol: Protocol,
    scenario: Scenario,
    condition: Condition,
    slot: tuple[int, int, bool],
    path: Path | None = None,
    metadata: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Fly one trial with a simulated participant, logging it to ``path`` (MCAP).

    Parameters
    ----------
    participant : SimulatedParticipant
        Who flies.
    protocol : Protocol
        The trial's goal and time limit.
    scenario : Scenario
        The experiment (obstacles, device, dt).
    condition : Condition
        The force law.
    slot : tuple
        ``(position, trial, practice)``.
    path : pathlib.Path, optional
        The trial's log (None: no log).
    metadata : dict, optional
        The log's metadata (participant, condition, trial …).

    Returns
    -------
    dict
        :func:`trial_metrics`.
    """
    position, trial, practice = slot
    flown = replace(
        scenario,
        operator=participant.hand,
        plan=participant.intention(protocol, scenario, position, trial, practice),
        duration=protocol.duration_s,
    )
    if path is None:
        return trial_metrics(flown.simulate(condition.law, "point"), protocol, flown)
    with McapRecorder(path, metadata or {}, scene=foxglove_scene(flown)) as recorder:
        run = flown.simulate(
            condition.law,
            "point",
            on_control=recorder.control,
            on_servo=recorder.servo,
            on_fault=recorder.fault,
        )
        metrics = trial_metrics(run, protocol, flown)
        recorder.summary["trial"] = metrics
    return metrics
