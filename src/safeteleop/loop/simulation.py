r"""The one simulation loop: operator and device at the servo rate, controller at 1/dt.

Multi-rate, fixed step (SPEC §4, paper Fig. 1):

- every control period ``dt`` (20 Hz in the paper) the controller samples the
  stylus, computes ``x2d`` and ``u_ref = (x2d − v)/dt``, and the haptic generator
  computes ``F``; both are held until the next period;
- every servo period (1 ms for the Touch) the operator feels the held device
  force ``c_F F`` and moves the stylus, and the plant is advanced under the held
  ``u_ref`` plus any disturbance.

Any :class:`~safeteleop.loop.plants.Plant` and any
:class:`~safeteleop.law.generators.HapticGenerator` plug in unchanged. A recorder
callback receives every control step and every servo tick as it happens, so a
log is complete up to the moment a run is interrupted.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.barriers import Barrier
from safeteleop.law.generators import HapticGenerator
from safeteleop.loop.channel import LINKS, Channel, ChannelModel
from safeteleop.loop.device import DeviceProfile, ForceOutput
from safeteleop.loop.faults import Fault, FaultEvent, FaultHandler, FaultPolicy, Verdict
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import Disturbance, Plant
from safeteleop.validation import FloatArray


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


@dataclass
class SimulationResult:
    """The recorded signals of one run, at the control rate and at the servo rate.

    Control-rate arrays are ``(n, m)`` (``h`` is ``(n, nb)``, ``t`` and ``energy``
    are ``(n,)``); the value at row ``i`` is what held over ``[t_i, t_i + dt)``.
    """

    dt: float
    t: FloatArray
    p: FloatArray
    v: FloatArray
    x2d: FloatArray
    u_ref: FloatArray
    u_cbf: FloatArray
    F_ref: FloatArray
    F: FloatArray
    energy: FloatArray
    h: FloatArray
    d_m: FloatArray
    force_n: FloatArray
    servo_t: FloatArray
    servo_p: FloatArray
    servo_d_m: FloatArray
    servo_force_n: FloatArray
    servo_contact: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    final_p: FloatArray = field(default_factory=lambda: np.zeros(0))
    final_v: FloatArray = field(default_factory=lambda: np.zeros(0))
    enabled: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    faults: dict[str, int] = field(default_factory=dict)
    fault_events: list[FaultEvent] = field(default_factory=list)
    channel: dict[str, dict[str, int]] = field(default_factory=dict)


def barrier_values(barriers: Sequence[Barrier], p: FloatArray) -> FloatArray:
    """Return ``h_i(p)`` for every barrier, shape ``(..., nb)``.

    Parameters
    ----------
    barriers : sequence of Barrier
        The obstacles.
    p : numpy.ndarray
        Positions ``(..., m)``; a non-finite position (a faulty state) gets NaN values.

    Returns
    -------
    numpy.ndarray
        Barrier values.
    """
    p = np.asarray(p, dtype=float)
    finite = np.all(np.isfinite(p), axis=-1)
    if np.all(finite):
        return np.stack([np.asarray(b.value(p)) for b in barriers], axis=-1)
    values = np.full((*p.shape[:-1], len(barriers)), np.nan)
    if np.any(finite):
        values[finite] = barrier_values(barriers, p[finite])
    return values


def simulate(plant: Plant, generator: HapticGenerator, operator: SimulatedOperator,
             device: DeviceProfile, barriers: Sequence[Barrier], duration: float, *,
             start_position: ArrayLike, start_velocity: ArrayLike,
             disturbance: Disturbance | None = None,
             on_control: Callable[[ControlStep], None] | None = None,
             on_servo: Callable[[float, FloatArray, FloatArray, bool], None] | None = None,
             channel: ChannelModel | None = None, faults: FaultPolicy | None = None,
             on_fault: Callable[[float, Fault, bool], None] | None = None, loop: int = 0,
             ) -> SimulationResult:
    """Fly one closed loop and return every signal.

    Parameters
    ----------
    plant : Plant
        The UAV model.
    generator : HapticGenerator
        The force-feedback law; its ``dt`` is the control period.
    operator : SimulatedOperator
        The person on the stylus.
    device : DeviceProfile
        Displacement→velocity map, force scale and limits.
    barriers : sequence of Barrier
        The obstacles (for the recorded ``h``).
    duration : float
        Flight time, s.
    start_position, start_velocity : array_like
        Initial UAV state.
    disturbance : callable, optional
        ``w(t)``: disturbance acceleration (m/s²) or None.
    on_control : callable, optional
        Called with each :class:`ControlStep` as it happens.
    on_servo : callable, optional
        Called with ``(t, d_m, force_n, contact)`` at every servo tick (``contact``:
        the plant touches an obstacle, for plants that sense contacts).
    channel : ChannelModel, optional
        The network on the UAV state and command links (default: ideal).
    faults : FaultPolicy, optional
        Watchdog timeouts (default :class:`~safeteleop.loop.faults.FaultPolicy`).
    on_fault : callable, optional
        Called with ``(t, fault, active)`` on every fault onset and clearance.
    loop : int
        Index of the channel's random streams (the batch simulator's loop index).

    Returns
    -------
    SimulationResult
        The recorded run.
    """
    dt = generator.dt
    servo = device.servo_period
    ticks = round(dt / servo)
    if ticks < 1 or abs(ticks * servo - dt) > 1e-9 * dt:
        raise ValueError(f"dt ({dt:g} s) must be a whole number of servo periods ({servo:g} s)")
    steps = round(validation.positive("duration", duration) / dt)
    station = Station(generator, device, barriers, operator.dim, faults or FaultPolicy(),
                      channel, loop, on_fault, log_level=logging.INFO)
    generator.reset()
    operator.reset()
    plant.reset(start_position, start_velocity)
    m = operator.dim
    records: dict[str, list] = {name: [] for name in (
        "t", "p", "v", "x2d", "u_ref", "u_cbf", "F_ref", "F", "energy", "h", "d_m", "force_n",
        "enabled")}
    servo_t = np.empty(steps * ticks)
    servo_p = np.empty((steps * ticks, m))
    servo_d = np.empty((steps * ticks, m))
    servo_f = np.empty((steps * ticks, m))
    servo_contact = np.zeros(steps * ticks, dtype=bool)
    d = operator.d.copy()
    for i in range(steps):
        t = i * dt
        step = station.control(t, plant.position.copy(), plant.velocity.copy(), d, t)
        for name in records:
            records[name].append(getattr(step, name))
        if on_control is not None:
            on_control(step)
        for j in range(ticks):
            tick_t = t + j * servo
            w = disturbance(tick_t) if disturbance is not None else None
            rendered = station.output.tick()
            plant.step(step.u_ref, servo, w)
            d = operator.step(rendered)
            index = i * ticks + j
            servo_t[index] = tick_t + servo
            servo_p[index] = plant.position
            servo_d[index] = d
            servo_f[index] = rendered
            contact = bool(getattr(plant, "in_contact", False))
            servo_contact[index] = contact
            if on_servo is not None:
                on_servo(tick_t + servo, d, rendered, contact)
    arrays = {name: np.array(values) for name, values in records.items()}
    return SimulationResult(dt=dt, servo_t=servo_t, servo_p=servo_p, servo_d_m=servo_d,
                            servo_force_n=servo_f, servo_contact=servo_contact,
                            final_p=plant.position.copy(), final_v=plant.velocity.copy(),
                            faults=station.handler.summary(),
                            fault_events=list(station.handler.events),
                            channel=station.network_stats(), **arrays)


class Station:
    """The operator station at each control instant, as every loop runs it.

    It holds the newest UAV state received (over the state link when there is a
    network), asks the watchdogs (:class:`~safeteleop.loop.faults.FaultHandler`), steps the
    force law or keeps the safe state, sends the command (over the command link, where
    the UAV zeroes a stale one), and hands the force to the device's output stage
    (:class:`~safeteleop.loop.device.ForceOutput`, ticked by the caller at the servo rate).
    :func:`simulate` and the live loop both use it; the batch simulator is its
    vectorised twin (tested equal).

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
    """

    def __init__(self, generator: HapticGenerator, device: DeviceProfile,
                 barriers: Sequence[Barrier], dim: int, policy: FaultPolicy,
                 channel: ChannelModel | None = None, loop: int = 0,
                 on_fault: Callable[[float, Fault, bool], None] | None = None,
                 log_level: int = logging.WARNING, period: float | None = None) -> None:
        self.generator = generator
        self.device = device
        self.barriers = tuple(barriers)
        self.policy = policy
        self.dim = dim
        self.handler = FaultHandler(policy, on_event=on_fault, log_level=log_level)
        self.output = ForceOutput(device, self.dim, period)
        self.links = ({name: Channel(channel, name, loop) for name in LINKS}
                      if channel is not None and not channel.ideal else None)
        self.arm_message = ""
        self.verdict = Verdict(enabled=False, active=frozenset(), waiting=True)

    def control(self, t: float, p_uav: FloatArray, v_uav: FloatArray, d_m: FloatArray,
                input_arrival: float, arm: bool = False,
                state_arrival: float | None = None) -> ControlStep:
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
                self.handler.state(arrival, p_uav, v_uav)
        else:
            self.links["state"].send(t, (p_uav, v_uav))
            held = self.links["state"].receive(t)
            p, v = held.payload if held is not None else (zero + np.nan, zero + np.nan)
            if held is not None:
                self.handler.state(held.arrival_s, p, v)
        x2d_operator = self.device.commanded_velocity(d_m)
        if input_arrival > -math.inf:
            self.handler.input(input_arrival, x2d_operator)
        if arm:
            refusal = self.handler.arm(t)
            self.arm_message = f"arm refused: {refusal}" if refusal else "armed"
        # The budget of the period that just ended (the output's ticks ran since).
        self.handler.note(t, Fault.CONTINUOUS_FORCE, self.output.over_budget)
        verdict = self.verdict = self.handler.assess(t)
        if verdict.enabled:
            F = self.generator.step(p, v, x2d_operator)
            F_ref = self.generator.reference_force
            x2d = x2d_operator
        else:  # the safe state: command zero, the law paused (its tank kept)
            F, F_ref, x2d = zero, zero, zero
        command = x2d
        if self.links is not None:
            self.links["command"].send(t, x2d)
            held_command = self.links["command"].receive(t)
            fresh = held_command is not None and self.policy.command_fresh(
                t, held_command.arrival_s)
            self.handler.note(t, Fault.STALE_COMMAND, held_command is not None and not fresh)
            command = held_command.payload if fresh and held_command is not None else zero
        u_ref = np.where(np.isfinite(v_uav), (command - v_uav) / dt, 0.0)
        force_n = self.device.device_force(F)
        self.output.hold(force_n if verdict.enabled else None, verdict.enabled)
        return ControlStep(t=t, p=p_uav, v=v_uav, x2d=x2d, u_ref=u_ref, u_cbf=u_ref + F_ref,
                           F_ref=F_ref, F=F, energy=float(self.generator.energy),
                           h=barrier_values(self.barriers, p_uav),
                           d_m=np.array(d_m, dtype=float), force_n=force_n,
                           enabled=verdict.enabled, fault=verdict.reason)

    def network_stats(self) -> dict[str, dict[str, int]]:
        """Return each link's packet counts (empty without a network)."""
        return {name: link.stats.as_dict() for name, link in (self.links or {}).items()}


def shadow_forces(generator: HapticGenerator, flight: SimulationResult,
                  on_control: Callable[[ControlStep], None] | None = None,
                  ) -> SimulationResult:
    """Evaluate ``generator`` on a recorded flight without rendering it (paper Fig. 4b).

    Parameters
    ----------
    generator : HapticGenerator
        The force law to evaluate.
    flight : SimulationResult
        The recorded states and commands.
    on_control : callable, optional
        Called with each evaluated :class:`ControlStep`.

    Returns
    -------
    SimulationResult
        The flight with ``F_ref``, ``F``, ``u_cbf`` and ``energy`` of this generator.
    """
    generator.reset()
    F = np.empty_like(flight.F)
    F_ref = np.empty_like(flight.F_ref)
    energy = np.empty_like(flight.energy)
    for i in range(flight.t.size):
        F[i] = generator.step(flight.p[i], flight.v[i], flight.x2d[i])
        F_ref[i] = generator.reference_force
        energy[i] = float(generator.energy)
        if on_control is not None:
            on_control(ControlStep(
                t=float(flight.t[i]), p=flight.p[i], v=flight.v[i], x2d=flight.x2d[i],
                u_ref=flight.u_ref[i], u_cbf=flight.u_ref[i] + F_ref[i], F_ref=F_ref[i],
                F=F[i], energy=float(energy[i]), h=flight.h[i], d_m=flight.d_m[i],
                force_n=flight.force_n[i]))
    return SimulationResult(
        dt=flight.dt, t=flight.t, p=flight.p, v=flight.v, x2d=flight.x2d, u_ref=flight.u_ref,
        u_cbf=flight.u_ref + F_ref, F_ref=F_ref, F=F, energy=energy, h=flight.h,
        d_m=flight.d_m, force_n=flight.force_n, servo_t=flight.servo_t,
        servo_p=flight.servo_p, servo_d_m=flight.servo_d_m, servo_force_n=flight.servo_force_n,
        servo_contact=flight.servo_contact,
        final_p=flight.final_p, final_v=flight.final_v, enabled=flight.enabled,
        faults=flight.faults, fault_events=flight.fault_events, channel=flight.channel)
