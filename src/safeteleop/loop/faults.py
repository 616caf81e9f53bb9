"""Run-time faults in one place: stale or non-finite signals → a safe state, a reason, a count.

The simulation loop, the batch simulator, the live loop and the ROS generator node
all decide with this module (:func:`is_stale`, :func:`signal_faults` and :class:`FaultHandler`):

- **operator input** (stylus displacement or its commanded velocity) older than
  ``stale_input_s`` (0.5 s: a page closed, a gamepad unplugged, a device driver
  gone) or non-finite;
- **UAV state** (position and velocity) older than ``stale_state_s`` (0.1 s) or
  non-finite, or — where the station checks it (:class:`~safeteleop.loop.station.Station`'s
  ``plausible``: states that arrive over a link, ROS and the live page) — *implausible*:
  faster than ``max_speed_m_s``, moved further since the last state than that speed allows
  (plus ``jump_slack_m``), deeper than ``max_depth_m`` inside an obstacle, or further than
  ``workspace_m`` from the origin. A sensor, a link or an attacker that sends such a state
  gets the safe state and a logged reason, and the loop resumes only after a re-arm;

either gives the safe state: commanded velocity zero (the UAV brakes and holds)
and the force ramped to zero (the ramp is the device's,
:class:`~safeteleop.loop.device.ForceOutput`). "Older" is the time since the newest
sample *arrived*, on the receiver's clock, so a steady stream that is merely
delayed is not stale (delay is the channel model's business, not a fault).

Recovery needs fresh, finite data; for the operator input it also needs an
explicit re-arm (:meth:`FaultHandler.arm`) with the stylus at rest in the
dead-zone, so a person who comes back does not find the UAV flying off with
a stale hand position. Before the first input arrives the loop waits (safe state,
not a fault). On the UAV side a command older than ``stale_command_s`` counts as
zero (:meth:`FaultPolicy.command_fresh`).

Every fault onset is counted per kind and logged once with its reason; the
counters go into the logs and summaries.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.validation import FloatArray

logger = logging.getLogger(__name__)


class Fault(enum.Enum):
    """What went wrong (the value is the reason written to logs and pages)."""

    STALE_INPUT = "operator input stale"
    NONFINITE_INPUT = "operator input not finite"
    STALE_STATE = "UAV state stale"
    NONFINITE_STATE = "UAV state not finite"
    STALE_COMMAND = "command at the UAV stale"
    IMPLAUSIBLE_STATE = "UAV state implausible"
    CONTINUOUS_FORCE = "device force above its continuous rating"
    INPUT_OUT_OF_RANGE = "operator input out of the device's range (clipped or refused)"


SAFE_STATE = "command zero, force ramped off"
#: Faults decided elsewhere and recorded with :meth:`FaultHandler.note`.
NOTED = frozenset({Fault.STALE_COMMAND, Fault.CONTINUOUS_FORCE, Fault.INPUT_OUT_OF_RANGE})
#: Faults that mean the safe state (the UAV zeroes a stale command itself).
SAFE_STATE_FAULTS = frozenset(set(Fault) - {Fault.CONTINUOUS_FORCE, Fault.INPUT_OUT_OF_RANGE})


@dataclass(frozen=True)
class FaultPolicy:
    """Timeouts of the watchdogs (s) and whether operator input must be re-armed.

    Parameters
    ----------
    stale_input_s : float
        Operator input older than this is stale (> 0).
    stale_state_s : float
        UAV state older than this is stale (> 0).
    stale_command_s : float
        At the UAV, a command older than this counts as zero (> 0).
    rearm : bool
        Operator input recovers only after :meth:`FaultHandler.arm`.
    max_speed_m_s : float
        A UAV state faster than this is implausible, m/s (> 0).
    jump_slack_m : float
        A position may move this much more between two states than the largest speed
        allows (sensor noise, a re-localisation), m.
    max_depth_m : float
        A position deeper than this inside an obstacle is implausible, m (> 0).
    workspace_m : float
        A position further than this from the origin is implausible, m (> 0).
    """

    stale_input_s: float = validation.bounded(0.5, strict=True, maximum=60.0)
    stale_state_s: float = validation.bounded(0.1, strict=True, maximum=60.0)
    stale_command_s: float = validation.bounded(0.5, strict=True, maximum=60.0)
    rearm: bool = True
    max_speed_m_s: float = validation.bounded(20.0, strict=True, maximum=1000.0)
    jump_slack_m: float = validation.bounded(0.2, maximum=1000.0)
    max_depth_m: float = validation.bounded(1.0, strict=True, maximum=1e4)
    workspace_m: float = validation.bounded(1e4, strict=True, maximum=1e6)

    def __post_init__(self) -> None:
        validation.check_fields(self)

    def command_fresh(self, now: float, arrival: float) -> bool:
        """Whether the UAV may use a command that arrived at ``arrival`` (s).

        Parameters
        ----------
        now, arrival : float
            Times, s (``arrival`` is -inf before the first command).

        Returns
        -------
        bool
            False once the command is stale.
        """
        return not bool(is_stale(now - arrival, self.stale_command_s))


def is_stale(age: ArrayLike, timeout: float) -> np.ndarray:
    """Return where ``age`` exceeds ``timeout`` (NaN and inf ages are stale).

    Parameters
    ----------
    age : array_like
        Time since the newest sample arrived, s.
    timeout : float
        The watchdog's timeout, s.

    Returns
    -------
    numpy.ndarray
        Boolean, same shape as ``age``.
    """
    return ~(np.asarray(age, dtype=float) <= timeout)


def implausibility(
    policy: FaultPolicy,
    p: ArrayLike,
    v: ArrayLike,
    clearance: float,
    previous: tuple[float, FloatArray] | None,
    arrival: float,
) -> str | None:
    """Return why a finite UAV state cannot be true (None: plausible).

    Parameters
    ----------
    policy : FaultPolicy
        The limits.
    p, v : array_like
        Position (m) and velocity (m/s).
    clearance : float
        The smallest barrier value at ``p``, m (negative: inside an obstacle).
    previous : tuple, optional
        ``(arrival, p)`` of the last finite state (None: this is the first).
    arrival : float
        When this one arrived, s.

    Returns
    -------
    str or None
        The reason, with the numbers.
    """
    position = np.asarray(p, dtype=float)
    speed = _norm(np.asarray(v, dtype=float))
    if speed > policy.max_speed_m_s:
        return f"speed {speed:.3g} m/s above the UAV's {policy.max_speed_m_s:g} m/s"
    distance = _norm(position)
    if distance > policy.workspace_m:
        return f"position {distance:.3g} m from the origin, beyond {policy.workspace_m:g} m"
    if clearance < -policy.max_depth_m:
        return f"position {-clearance:.3g} m inside an obstacle (over {policy.max_depth_m:g} m)"
    if previous is not None:
        elapsed = max(0.0, arrival - previous[0])
        moved = _norm(position - previous[1])
        allowed = policy.max_speed_m_s * elapsed + policy.jump_slack_m
        if moved > allowed:
            return f"position jumped {moved:.3g} m in {elapsed:.3g} s (at most {allowed:.3g} m)"
    return None


def _norm(x: FloatArray) -> float:
    """Return ``‖x‖`` without overflow (``x`` finite)."""
    scale = float(np.max(np.abs(x))) if x.size else 0.0
    return scale * float(np.linalg.norm(x / scale)) if scale > 0 else 0.0


def signal_faults(
    arrived: ArrayLike, age: ArrayLike, finite_now: ArrayLike, timeout: float
) -> tuple[np.ndarray, np.ndarray]:
    """Return where a signal is stale and where it is fresh but not finite (batch-first).

    A signal that never arrived is neither: the loop waits for it.

    Parameters
    ----------
    arrived : array_like
        Whether any sample has arrived.
    age : array_like
        Time since the newest one arrived, s.
    finite_now : array_like
        Whether the newest one is finite.
    timeout : float
        The watchdog's timeout, s.

    Returns
    -------
    tuple of numpy.ndarray
        ``(stale, nonfinite)``, boolean.
    """
    received = np.asarray(arrived, dtype=bool)
    stale = received & is_stale(age, timeout)
    return stale, received & ~stale & ~np.asarray(finite_now, dtype=bool)


def finite(*values: ArrayLike) -> bool:
    """Whether every entry of every value is a finite number.

    Parameters
    ----------
    *values : array_like
        Arrays to check.

    Returns
    -------
    bool
        True when all are finite.
    """
    try:
        return all(bool(np.all(np.isfinite(np.asarray(v, dtype=float)))) for v in values)
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class Verdict:
    """What the loop may do now: ``enabled`` (command and force) and the active faults."""

    enabled: bool
    active: frozenset[Fault]
    waiting: bool = False
    #: ``(fault, why)`` where more can be said than the fault's kind.
    details: tuple[tuple[Fault, str], ...] = ()

    @property
    def reason(self) -> str:
        """Human-readable state ("" when enabled)."""
        if self.enabled:
            return ""
        if not self.active:
            return (
                "waiting for operator input and UAV state"
                if self.waiting
                else "not armed: re-arm with the stylus at rest"
            )
        said = dict(self.details)
        kinds = "; ".join(
            sorted(
                f"{fault.value} ({said[fault]})" if fault in said else fault.value
                for fault in self.active
            )
        )
        return f"{kinds}: {SAFE_STATE}"


FaultEvent = tuple[float, Fault, bool]
"""``(t, fault, active)``: a fault began (True) or cleared (False) at ``t``."""


@dataclass
class FaultHandler:
    """The station's watchdogs (see the module docstring). Times are seconds on one clock.

    Parameters
    ----------
    policy : FaultPolicy
        Timeouts and re-arming.
    on_event : callable, optional
        Called with ``(t, fault, active)`` on every onset and clearance.
    log_level : int
        Level of the onset messages (clearances are logged one level lower).
    counts : dict
        Onsets per fault kind so far (reset by :meth:`reset`).
    events : list
        ``(t, fault, active)`` of every onset and clearance so far.
    details : dict
        Why each active fault is active, where more can be said than its kind (an
        implausible state's numbers).
    """

    policy: FaultPolicy = field(default_factory=FaultPolicy)
    on_event: Callable[[float, Fault, bool], None] | None = None
    log_level: int = logging.WARNING
    counts: dict[Fault, int] = field(default_factory=dict)
    events: list[FaultEvent] = field(default_factory=list)
    details: dict[Fault, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget every sample and fault (counters included): a new run."""
        self._input_arrival = -math.inf
        self._state_arrival = -math.inf
        self._input_finite = True
        self._state_finite = True
        self._input_at_rest = False
        self._had_input = False
        self._armed = True
        self._active: set[Fault] = set()
        self._implausible: str | None = None
        self._last_state: tuple[float, FloatArray] | None = None
        self.counts = {fault: 0 for fault in Fault}
        self.events = []
        self.details = {}

    def input(self, arrival: float, x2d: ArrayLike) -> None:
        """Record operator input that arrived at ``arrival``.

        Parameters
        ----------
        arrival : float
            When it arrived, s.
        x2d : array_like
            The commanded velocity it gives, m/s (zero: the stylus rests in the dead-zone).
        """
        self._input_arrival = float(arrival)
        self._input_finite = finite(x2d)
        self._input_at_rest = self._input_finite and not np.any(np.asarray(x2d, dtype=float))
        self._had_input = True

    def state(
        self, arrival: float, p: ArrayLike, v: ArrayLike, clearance: float | None = None
    ) -> None:
        """Record a UAV state that arrived at ``arrival``.

        Parameters
        ----------
        arrival : float
            When it arrived, s.
        p, v : array_like
            Position and velocity.
        clearance : float, optional
            The smallest barrier value at ``p`` (m): given, the state is also checked for
            plausibility (:func:`implausibility`); the station gives it for states that
            arrive over a link.
        """
        self._state_arrival = float(arrival)
        self._state_finite = finite(p, v)
        if clearance is None or not self._state_finite:
            self._implausible = None
            return
        position = np.array(p, dtype=float)
        self._implausible = implausibility(
            self.policy, position, v, float(clearance), self._last_state, float(arrival)
        )
        self._last_state = (float(arrival), position)

    def arm(self, now: float) -> str | None:
        """Re-arm the operator input at ``now`` (s); return why it was refused (None: armed)."""
        if not self._had_input or is_stale(now - self._input_arrival, self.policy.stale_input_s):
            return "no fresh operator input"
        if not self._input_finite:
            return "operator input not finite"
        if not self._input_at_rest:
            return "stylus not at rest (bring it into the dead-zone)"
        self._armed = True
        return None

    @property
    def armed(self) -> bool:
        """Whether the operator input is armed."""
        return self._armed

    def assess(self, now: float) -> Verdict:
        """Return the :class:`Verdict` at ``now`` (s): enabled or the safe state, with reasons.

        Onsets and clearances are counted and logged.
        """
        active: set[Fault] = set()
        for arrived, arrival, finite_now, timeout, (stale, nonfinite) in (
            (
                self._had_input,
                self._input_arrival,
                self._input_finite,
                self.policy.stale_input_s,
                (Fault.STALE_INPUT, Fault.NONFINITE_INPUT),
            ),
            (
                self._state_arrival > -math.inf,
                self._state_arrival,
                self._state_finite,
                self.policy.stale_state_s,
                (Fault.STALE_STATE, Fault.NONFINITE_STATE),
            ),
        ):
            is_old, is_bad = signal_faults(arrived, now - arrival, finite_now, timeout)
            if is_old:
                active.add(stale)
            elif is_bad:
                active.add(nonfinite)
        state_fresh = not active & {Fault.STALE_STATE, Fault.NONFINITE_STATE}
        if self._implausible is not None and state_fresh and self._state_arrival > -math.inf:
            active.add(Fault.IMPLAUSIBLE_STATE)
            self.details[Fault.IMPLAUSIBLE_STATE] = self._implausible
        rearming = {Fault.STALE_INPUT, Fault.NONFINITE_INPUT, Fault.IMPLAUSIBLE_STATE}
        if active & rearming and self.policy.rearm:
            self._armed = False
        self._transitions(now, active)
        waiting = not self._had_input or self._state_arrival == -math.inf
        return Verdict(
            enabled=not active and not waiting and self._armed,
            active=frozenset(active),
            waiting=waiting,
            details=tuple((f, self.details[f]) for f in Fault if f in active and f in self.details),
        )

    def note(self, now: float, fault: Fault, active: bool) -> None:
        """Record a fault decided elsewhere (the UAV's stale command, the force budget).

        Parameters
        ----------
        now : float
            Time, s.
        fault : Fault
            Which.
        active : bool
            Began (True) or cleared (False); repeated calls with the same state are ignored.
        """
        current = set(self._active)
        if active:
            current.add(fault)
        else:
            current.discard(fault)
        self._transitions(now, current, only={fault})

    def _transitions(
        self,
        now: float,
        active: set[Fault],
        only: set[Fault] | None = None,
    ) -> None:
        scope = set(Fault) - NOTED if only is None else only
        for fault in [f for f in Fault if f in scope]:  # a fixed order for the events
            before, after = fault in self._active, fault in active
            if before == after:
                continue
            if after:
                self.counts[fault] += 1
                self._active.add(fault)
                detail = self.details.get(fault)
                logger.log(
                    self.log_level,
                    "t=%.3f s: %s%s: %s",
                    now,
                    fault.value,
                    f" ({detail})" if detail else "",
                    SAFE_STATE if fault in SAFE_STATE_FAULTS else "warning only",
                )
            else:
                self._active.discard(fault)
                logger.log(
                    max(self.log_level - 10, logging.DEBUG),
                    "t=%.3f s: cleared: %s",
                    now,
                    fault.value,
                )
            self.events.append((now, fault, after))
            if self.on_event is not None:
                self.on_event(now, fault, after)

    def summary(self) -> dict[str, int]:
        """Return the onset count of every fault kind (keys: the enum names, lower case)."""
        return {fault.name.lower(): count for fault, count in self.counts.items()}
