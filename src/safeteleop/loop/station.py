"""The operator station at each control instant, and the loop around it at the servo rate.

:class:`Station` is what every loop runs at a control instant (paper Fig. 1, with the
faults of :mod:`safeteleop.loop.faults` and the network of
:mod:`safeteleop.loop.channel`): the newest UAV state received, the watchdogs' verdict,
the force law or the safe state, the command sent to the UAV, and the force handed to
the device's output stage. :class:`ClosedLoop` adds a plant and (optionally) a
simulated operator and advances them at the servo rate; :func:`~safeteleop.loop.
simulation.simulate` and the live loop both run it.

The rules at the station and at the UAV are batch-first functions that the batch
simulator calls for all its loops at once: :func:`law_or_safe_state` (command zero,
force zero, the law paused with its tank kept), :func:`command_at_uav` (a stale
command counts as zero) and :func:`uav_acceleration` (``u_ref = (x2d − v)/dt``, zero
for a non-finite velocity).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from safeteleop.law.cbf.barriers import Barrier, barrier_values
from safeteleop.law.cbf.reference_force import reference_acceleration
from safeteleop.law.protocol import HapticGenerator
from safeteleop.loop.channel import LINKS, Channel, ChannelModel
from safeteleop.loop.device import DeviceProfile, ForceOutput, InputGuard
from safeteleop.loop.faults import Fault, FaultHandler, FaultPolicy, Verdict, is_stale
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import Disturbance, Plant
from safeteleop.validation import FloatArray


def law_or_safe_state(
    generator: HapticGenerator,
    enabled: ArrayLike,
    p: FloatArray,
    v: FloatArray,
    x2d: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Return ``(F, F_ref, x2d, command)``: the law where ``enabled``, the safe state elsewhere.

    The command sent is the generator's (:attr:`HapticGenerator.command
    <safeteleop.law.protocol.HapticGenerator.command>`): the person's ``x2d``, or with
    shared autonomy the CBF-filtered one. In the safe state the command and both forces
    are zero and the law is paused: its tank keeps its energy. Batch-first: ``enabled``
    has the batch shape of ``p``.

    Parameters
    ----------
    generator : HapticGenerator
        The force law.
    enabled : array_like
        Boolean, batch shape: whether each loop may fly.
    p, v : numpy.ndarray
        The UAV state ``(..., m)`` as received (anything where not enabled).
    x2d : numpy.ndarray
        The operator's command ``(..., m)``, m/s.

    Returns
    -------
    tuple of numpy.ndarray
        The rendered force and the reference force (m/s²), the person's command as the
        law saw it and the command sent (m/s; both zero in the safe state).
    """
    flying = np.asarray(enabled, dtype=bool)
    if not flying.any():  # nothing flies: the law is not stepped at all
        zero = np.zeros_like(np.asarray(x2d, dtype=float))
        return zero, zero.copy(), zero.copy(), zero.copy()
    paused = None if flying.all() else ~flying
    F = generator.step(p, v, x2d, paused=paused)
    command = generator.command
    if paused is not None:
        x2d = np.where(flying[..., None], x2d, 0.0)
        command = np.where(flying[..., None], command, 0.0)
    return F, generator.reference_force, x2d, command


def command_at_uav(
    payload: ArrayLike, arrived: ArrayLike, age: ArrayLike, policy: FaultPolicy
) -> tuple[FloatArray, np.ndarray]:
    """Return the command the UAV flies and whether it is stale (batch-first).

    A command older than ``policy.stale_command_s`` counts as zero, as does no command.

    Parameters
    ----------
    payload : array_like
        The newest command received ``(..., m)``, m/s.
    arrived : array_like
        Whether any command has arrived, batch shape.
    age : array_like
        Time since it arrived, s, batch shape.
    policy : FaultPolicy
        The timeout.

    Returns
    -------
    tuple of numpy.ndarray
        The command (m/s) and, batch shape, where a command arrived but is stale.
    """
    received = np.asarray(arrived, dtype=bool)
    stale = is_stale(age, policy.stale_command_s)
    usable = received & ~stale
    return np.where(usable[..., None], payload, 0.0), received & stale


def uav_acceleration(command: FloatArray, v: FloatArray, dt: float) -> FloatArray:
    """Return the UAV's ``u_ref = (x2d − v)/dt`` (paper eq. uref); zero where ``v`` is not finite.

    Parameters
    ----------
    command : numpy.ndarray
        The command the UAV flies ``(..., m)``, m/s.
    v : numpy.ndarray
        Its velocity ``(..., m)``, m/s.
    dt : float
        Control period, s.

    Returns
    -------
    numpy.ndarray
        ``u_ref``, m/s².
    """
    return np.where(np.isfinite(v), reference_acceleration(command, v, dt), 0.0)


@dataclass
class ControlStep:
    """Everything the loop knows at one control instant (SI units; forces in m/s² and N)."""

    t: float
    p: FloatArray
    v: FloatArray
    x2d: FloatArray
    u_ref: FloatArray
    u_cbf: FloatArray
    F_ref: FloatArray
    F: FloatArray
    energy: float
    h: FloatArray
    d_m: FloatArray
    force_n: FloatArray
    enabled: bool = True
    fault: str = ""
    #: The velocity command the UAV flies (after the link), m/s: ``x2d``, or with shared
    #: autonomy the CBF-filtered command (None: as ``x2d``).
    command: FloatArray | None = None
    #: The acceleration the UAV flies, m/s²: ``u_ref`` (the paper), or ``u_cbf`` with
    #: shared autonomy (None: as ``u_ref``).
    u_uav: FloatArray | None = None


class Station:
    """The operator station at each control instant, as every loop runs it.

    It holds the newest UAV state received (over the state link when there is a
    network), asks the watchdogs (:class:`~safeteleop.loop.faults.FaultHandler`), steps the
    force law or keeps the safe state, sends the command (over the command link, where
    the UAV zeroes a stale one), and hands the force to the device's output stage
    (:class:`~safeteleop.loop.device.ForceOutput`, ticked by the caller at the servo rate).
    :func:`~safeteleop.loop.simulation.simulate` and the live loop both use it; the
    batch simulator calls its rules (:func:`law_or_safe_state`, :func:`command_at_uav`,
    :func:`uav_acceleration`) for every loop at once.

    Parameters
    ----------
    generator : HapticGenerator
        The force law.
    device : DeviceProfile
        Map, force scale and output stage.
    barriers : sequence of Barrier
        Obstacles (for the recorded ``h``).
    dim : int
        Position dimension m.
    policy : FaultPolicy
        Watchdog timeouts.
    channel : ChannelModel, optional
        The network on the state and command links (None or ideal: none).
    loop : int
        Index of the channel's random streams.
    on_fault : callable, optional
        Called with ``(t, fault, active)`` on fault onsets and clearances.
    log_level : int
        Level of the fault messages.
    period : float, optional
        Tick of the device output, s (default the servo period).
    plausible : bool
        Check every UAV state for plausibility (``policy``'s largest speed, jump, depth
        and workspace; :func:`~safeteleop.loop.faults.implausibility`): for states that
        arrive from outside (ROS, the live page), not a modelled plant's.
    """

    def __init__(
        self,
        generator: HapticGenerator,
        device: DeviceProfile,
        barriers: Sequence[Barrier],
        dim: int,
        policy: FaultPolicy,
        channel: ChannelModel | None = None,
        loop: int = 0,
        on_fault: Callable[[float, Fault, bool], None] | None = None,
        log_level: int = logging.WARNING,
        period: float | None = None,
        plausible: bool = False,
    ) -> None:
        self.generator = generator
        self.plausible = plausible
        self.device = device
        self.barriers = tuple(barriers)
        self.policy = policy
        self.dim = dim
        self.handler = FaultHandler(policy, on_event=on_fault, log_level=log_level)
        self.output = ForceOutput(device, self.dim, period)
        self.guard = InputGuard(device, self.dim)
        self.links = (
            {name: Channel(channel, name, loop) for name in LINKS}
            if channel is not None and not channel.ideal
            else None
        )
        self.arm_message = ""
        self.verdict = Verdict(enabled=False, active=frozenset(), waiting=True)

    def control(
        self,
        t: float,
        p_uav: FloatArray,
        v_uav: FloatArray,
        d_m: FloatArray,
        input_arrival: float,
        arm: bool = False,
        state_arrival: float | None = None,
    ) -> ControlStep:
        """Run one control instant; return its step (``u_ref`` is the UAV's).

        Parameters
        ----------
        t : float
            Now, s.
        p_uav, v_uav : numpy.ndarray
            The UAV's state now (sent over the state link).
        d_m : numpy.ndarray
            The newest stylus displacement, m.
        input_arrival : float
            When it arrived, s (-inf: no input yet).
        arm : bool
            Re-arm the operator input (after recording this input).
        state_arrival : float, optional
            Without a network: when ``p_uav, v_uav`` arrived (default ``t``; -inf: no
            state yet), for a station fed by a real link (ROS).

        Returns
        -------
        ControlStep
            What happened.
        """
        dt = self.generator.dt
        zero = np.zeros(self.dim)
        p, v = p_uav, v_uav
        if self.links is None:
            arrival = t if state_arrival is None else state_arrival
            if arrival > -math.inf:
                self.handler.state(arrival, p_uav, v_uav, self._clearance(p_uav))
        else:
            self.links["state"].send(t, (p_uav, v_uav))
            held = self.links["state"].receive(t)
            p, v = held.payload if held is not None else (zero + np.nan, zero + np.nan)
            if held is not None:
                self.handler.state(held.arrival_s, p, v, self._clearance(p))
        d_m, out_of_range = self.guard.check(input_arrival, d_m)
        x2d_operator = self.device.commanded_velocity(d_m)
        if input_arrival > -math.inf:
            self.handler.input(input_arrival, x2d_operator)
            self.handler.note(t, Fault.INPUT_OUT_OF_RANGE, out_of_range)
        if arm:
            refusal = self.handler.arm(t)
            self.arm_message = f"arm refused: {refusal}" if refusal else "armed"
        # The budget of the period that just ended (the output's ticks ran since).
        self.handler.note(t, Fault.CONTINUOUS_FORCE, self.output.over_budget)
        verdict = self.verdict = self.handler.assess(t)
        F, F_ref, x2d, sent = law_or_safe_state(self.generator, verdict.enabled, p, v, x2d_operator)
        command = sent
        if self.links is not None:
            self.links["command"].send(t, sent)
            held_command = self.links["command"].receive(t)
            arrived = held_command is not None
            command, stale = command_at_uav(
                held_command.payload if held_command is not None else zero,
                arrived,
                t - held_command.arrival_s if held_command is not None else math.inf,
                self.policy,
            )
            self.handler.note(t, Fault.STALE_COMMAND, bool(stale))
        u_uav = uav_acceleration(command, v_uav, dt)
        # The paper's u_ref on the person's command; what the UAV flies is u_uav (equal
        # to it with the person in authority over an ideal link).
        u_ref = uav_acceleration(x2d, v_uav, dt)
        force_n = self.device.device_force(F)
        self.output.hold(force_n if verdict.enabled else None, verdict.enabled)
        return ControlStep(
            t=t,
            p=p_uav,
            v=v_uav,
            x2d=x2d,
            u_ref=u_ref,
            u_cbf=u_ref + F_ref,
            F_ref=F_ref,
            F=F,
            energy=float(self.generator.energy),
            h=barrier_values(self.barriers, p_uav),
            d_m=np.array(d_m, dtype=float),
            force_n=force_n,
            enabled=verdict.enabled,
            fault=verdict.reason,
            command=command,
            u_uav=u_uav,
        )

    def _clearance(self, p: FloatArray) -> float | None:
        """Return the smallest barrier value at ``p`` where states are checked (None: not)."""
        if not self.plausible:
            return None
        with np.errstate(all="ignore"):
            values = barrier_values(self.barriers, p)
        return float(np.min(values)) if np.size(values) else math.inf

    def network_stats(self) -> dict[str, dict[str, int]]:
        """Return each link's packet counts (empty without a network)."""
        return {name: link.stats.as_dict() for name, link in (self.links or {}).items()}


class ClosedLoop:
    """A :class:`Station`, a plant and optionally a simulated operator, at the servo rate.

    Every control instant :meth:`control` runs the station on the plant's state;
    every servo tick :meth:`servo` renders the device force, advances the plant under
    the held ``u_ref`` (plus the disturbance) and lets the operator feel the force.

    Parameters
    ----------
    station : Station
        The operator station.
    plant : Plant
        The UAV.
    operator : SimulatedOperator, optional
        The person on the stylus (None: the input comes from elsewhere).
    disturbance : callable, optional
        ``w(t)``, disturbance acceleration (m/s²) or None.
    """

    def __init__(
        self,
        station: Station,
        plant: Plant,
        operator: SimulatedOperator | None = None,
        disturbance: Disturbance | None = None,
    ) -> None:
        self.station = station
        self.plant = plant
        self.operator = operator
        self.disturbance = disturbance
        self.period = station.output.period
        self.u_ref = np.zeros(station.dim)

    def control(
        self, t: float, d_m: FloatArray, input_arrival: float, arm: bool = False
    ) -> ControlStep:
        """Run the station on the plant's state now; hold its ``u_ref``.

        Parameters
        ----------
        t : float
            Now, s.
        d_m : numpy.ndarray
            The newest stylus displacement, m.
        input_arrival : float
            When it arrived, s (-inf: no input yet).
        arm : bool
            Re-arm the operator input.

        Returns
        -------
        ControlStep
            What happened.
        """
        step = self.station.control(
            t, self.plant.position.copy(), self.plant.velocity.copy(), d_m, input_arrival, arm=arm
        )
        self.u_ref = step.u_uav if step.u_uav is not None else step.u_ref
        return step

    def servo(self, t: float) -> FloatArray:
        """Advance one servo tick that starts at ``t``; return the rendered force, N.

        Parameters
        ----------
        t : float
            Start of the tick, s.

        Returns
        -------
        numpy.ndarray
            The device force felt over the tick.
        """
        rendered = self.station.output.tick()
        w = self.disturbance(t) if self.disturbance is not None else None
        self.plant.step(self.u_ref, self.period, w)
        if self.operator is not None:
            self.operator.step(rendered)
        return rendered
