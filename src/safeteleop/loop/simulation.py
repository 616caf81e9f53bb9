r"""The one simulation loop: operator and device at the servo rate, controller at 1/dt.

Multi-rate, fixed step (SPEC §4, paper Fig. 1):

- every control period ``dt`` (20 Hz in the paper) the controller samples the
  stylus, computes ``x2d`` and ``u_ref = (x2d − v)/dt``, and the haptic generator
  computes ``F``; both are held until the next period;
- every servo period (1 ms for the Touch) the operator feels the held device
  force ``c_F F`` and moves the stylus, and the plant is advanced under the held
  ``u_ref`` plus any disturbance.

The control instant is the :class:`~safeteleop.loop.station.Station`'s and the servo
tick the :class:`~safeteleop.loop.station.ClosedLoop`'s, the same objects the live loop
runs. Any :class:`~safeteleop.loop.plants.Plant` and any law of the registry
(:mod:`safeteleop.law.registry`) plug in unchanged. A recorder callback receives every
control step and every servo tick as it happens, so a log is complete up to the moment
a run is interrupted. :func:`simulate` and
:func:`~safeteleop.loop.batch.simulator.simulate_batch` take the same arguments in the same
order (one plant and one operator, or a population).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.cbf.barriers import Barrier
from safeteleop.law.cbf.filter import DEFAULT_K
from safeteleop.law.protocol import HapticGenerator
from safeteleop.law.registry import Law
from safeteleop.loop.channel import ChannelModel
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.faults import Fault, FaultEvent, FaultPolicy
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import Disturbance, Plant
from safeteleop.loop.station import ClosedLoop, ControlStep, Station
from safeteleop.validation import FloatArray


@dataclass
class SimulationResult:
    """The recorded signals of one run, at the control rate and at the servo rate.

    Control-rate arrays are ``(n, m)`` (``h`` is ``(n, nb)``, ``t`` and ``energy``
    are ``(n,)``); the value at row ``i`` is what held over ``[t_i, t_i + dt)``.

    Attributes
    ----------
    dt : float
        Control period, s.
    t, p, v, x2d, u_ref, u_cbf, F_ref, F, energy, h, d_m, force_n : numpy.ndarray
        Control-rate signals (the fields of
        :class:`~safeteleop.loop.station.ControlStep`).
    servo_t, servo_p, servo_d_m, servo_force_n, servo_contact : numpy.ndarray
        Servo-rate time (end of each tick), position, stylus, device force and contact.
    final_p, final_v : numpy.ndarray
        The plant's state at the end.
    enabled : numpy.ndarray
        Control steps flown (not in the safe state).
    faults : dict
        Fault onsets by kind; ``fault_events`` lists them with their clearances.
    fault_events : list
        ``(t, fault, active)`` in order.
    channel : dict
        Packet counts of each network link (empty without a network).
    command : numpy.ndarray
        The velocity command the UAV flew at each control step, m/s (``x2d`` with the
        person in authority over an ideal link; empty where not recorded).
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
    command: FloatArray = field(default_factory=lambda: np.zeros(0))


def simulate(
    law: Law,
    barriers: Sequence[Barrier],
    plant: Plant,
    operator: SimulatedOperator,
    device: DeviceProfile,
    duration: float,
    *,
    dt: float,
    K: Sequence[float] = DEFAULT_K,
    start_position: ArrayLike,
    start_velocity: ArrayLike | None = None,
    disturbance: Disturbance | None = None,
    channel: ChannelModel | None = None,
    faults: FaultPolicy | None = None,
    on_control: Callable[[ControlStep], None] | None = None,
    on_servo: Callable[[float, FloatArray, FloatArray, bool], None] | None = None,
    on_fault: Callable[[float, Fault, bool], None] | None = None,
    loop: int = 0,
) -> SimulationResult:
    """Fly one closed loop of ``law`` and return every signal.

    The same arguments, in the same order, as
    :func:`~safeteleop.loop.batch.simulator.simulate_batch`, with one plant and one operator in
    place of a population.

    Parameters
    ----------
    law : Law
        The force law (:mod:`safeteleop.law.registry`).
    barriers : sequence of Barrier
        The obstacles.
    plant : Plant
        The UAV model.
    operator : SimulatedOperator
        The person on the stylus.
    device : DeviceProfile
        Displacement→velocity map, force scale and limits.
    duration : float
        Flight time, s.
    dt : float
        Control period, s (a whole number of servo periods).
    K : pair of float
        CBF gains.
    start_position, start_velocity : array_like
        Initial UAV state (default velocity: rest).
    disturbance : callable, optional
        ``w(t)``: disturbance acceleration (m/s²) or None.
    channel : ChannelModel, optional
        The network on the UAV state and command links (default: ideal).
    faults : FaultPolicy, optional
        Watchdog timeouts (default :class:`~safeteleop.loop.faults.FaultPolicy`).
    on_control : callable, optional
        Called with each :class:`~safeteleop.loop.station.ControlStep` as it happens.
    on_servo : callable, optional
        Called with ``(t, d_m, force_n, contact)`` at every servo tick (``contact``:
        the plant touches an obstacle, for plants that sense contacts).
    on_fault : callable, optional
        Called with ``(t, fault, active)`` on every fault onset and clearance.
    loop : int
        Index of the channel's random streams (the batch simulator's loop index).

    Returns
    -------
    SimulationResult
        The recorded run.
    """
    ticks = device.ticks_per(dt)
    steps = round(validation.positive("duration", duration) / dt)
    generator = law.create(barriers, dt, K, command_limit=device.max_command_speed(operator.dim))
    station = Station(
        generator,
        device,
        barriers,
        operator.dim,
        faults or FaultPolicy(),
        channel,
        loop,
        on_fault,
        log_level=logging.INFO,
    )
    operator.reset()
    velocity = np.zeros(operator.dim) if start_velocity is None else start_velocity
    plant.reset(start_position, velocity)
    closed = ClosedLoop(station, plant, operator, disturbance)
    m = operator.dim
    records: dict[str, list] = {
        name: []
        for name in (
            "t",
            "p",
            "v",
            "x2d",
            "u_ref",
            "u_cbf",
            "F_ref",
            "F",
            "energy",
            "h",
            "d_m",
            "force_n",
            "enabled",
            "command",
        )
    }
    servo = closed.period
    servo_t = np.empty(steps * ticks)
    servo_p = np.empty((steps * ticks, m))
    servo_d = np.empty((steps * ticks, m))
    servo_f = np.empty((steps * ticks, m))
    servo_contact = np.zeros(steps * ticks, dtype=bool)
    for i in range(steps):
        t = i * dt
        step = closed.control(t, operator.d.copy(), t)
        for name in records:
            records[name].append(getattr(step, name))
        if on_control is not None:
            on_control(step)
        for j in range(ticks):
            tick_t = t + j * servo
            rendered = closed.servo(tick_t)
            index = i * ticks + j
            servo_t[index] = tick_t + servo
            servo_p[index] = plant.position
            servo_d[index] = operator.d
            servo_f[index] = rendered
            contact = bool(getattr(plant, "in_contact", False))
            servo_contact[index] = contact
            if on_servo is not None:
                on_servo(tick_t + servo, operator.d, rendered, contact)
    arrays = {name: np.array(values) for name, values in records.items()}
    return SimulationResult(
        dt=dt,
        servo_t=servo_t,
        servo_p=servo_p,
        servo_d_m=servo_d,
        servo_force_n=servo_f,
        servo_contact=servo_contact,
        final_p=plant.position.copy(),
        final_v=plant.velocity.copy(),
        faults=station.handler.summary(),
        fault_events=list(station.handler.events),
        channel=station.network_stats(),
        **arrays,
    )


def shadow_forces(
    generator: HapticGenerator,
    flight: SimulationResult,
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
        Called with each evaluated :class:`~safeteleop.loop.station.ControlStep`.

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
            on_control(
                ControlStep(
                    t=float(flight.t[i]),
                    p=flight.p[i],
                    v=flight.v[i],
                    x2d=flight.x2d[i],
                    u_ref=flight.u_ref[i],
                    u_cbf=flight.u_ref[i] + F_ref[i],
                    F_ref=F_ref[i],
                    F=F[i],
                    energy=float(energy[i]),
                    h=flight.h[i],
                    d_m=flight.d_m[i],
                    force_n=flight.force_n[i],
                )
            )
    return SimulationResult(
        dt=flight.dt,
        t=flight.t,
        p=flight.p,
        v=flight.v,
        x2d=flight.x2d,
        u_ref=flight.u_ref,
        u_cbf=flight.u_ref + F_ref,
        F_ref=F_ref,
        F=F,
        energy=energy,
        h=flight.h,
        d_m=flight.d_m,
        force_n=flight.force_n,
        servo_t=flight.servo_t,
        servo_p=flight.servo_p,
        servo_d_m=flight.servo_d_m,
        servo_force_n=flight.servo_force_n,
        servo_contact=flight.servo_contact,
        final_p=flight.final_p,
        final_v=flight.final_v,
        enabled=flight.enabled,
        faults=flight.faults,
        fault_events=flight.fault_events,
        channel=flight.channel,
    )
