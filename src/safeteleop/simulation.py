r"""The one simulation loop: operator and device at the servo rate, controller at 1/dt.

Multi-rate, fixed step (SPEC §4, paper Fig. 1):

- every control period ``dt`` (20 Hz in the paper) the controller samples the
  stylus, computes ``x2d`` and ``u_ref = (x2d − v)/dt``, and the haptic generator
  computes ``F``; both are held until the next period;
- every servo period (1 ms for the Touch) the operator feels the held device
  force ``c_F F`` and moves the stylus, and the plant is advanced under the held
  ``u_ref`` plus any disturbance.

Any :class:`~safeteleop.plants.Plant` and any
:class:`~safeteleop.generators.HapticGenerator` plug in unchanged. A recorder
callback receives every control step and every servo tick as it happens, so a
log is complete up to the moment a run is interrupted.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.barriers import Barrier
from safeteleop.device import DeviceProfile
from safeteleop.generators import HapticGenerator
from safeteleop.operator import SimulatedOperator
from safeteleop.plants import Plant
from safeteleop.validation import FloatArray


@dataclass(frozen=True)
class Gust:
    """A wind gust: a half-sine disturbance acceleration on the plant.

    Parameters
    ----------
    start_s : float
        Onset, s.
    duration_s : float
        Length, s, > 0.
    acceleration : tuple of float
        Peak disturbance acceleration ``(m,)``, m/s².
    """

    start_s: float
    duration_s: float
    acceleration: tuple[float, ...]

    def __post_init__(self) -> None:
        validation.nonnegative("start_s", self.start_s)
        validation.positive("duration_s", self.duration_s)
        validation.vectors("acceleration", self.acceleration)

    def __call__(self, t: float) -> FloatArray | None:
        """Return the disturbance acceleration at ``t`` (None outside the gust).

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        numpy.ndarray or None
            ``(m,)`` m/s².
        """
        phase = (t - self.start_s) / self.duration_s
        if not 0.0 <= phase <= 1.0:
            return None
        return np.asarray(self.acceleration) * np.sin(np.pi * phase)


Disturbance = Callable[[float], FloatArray | None]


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


def barrier_values(barriers: Sequence[Barrier], p: FloatArray) -> FloatArray:
    """Return ``h_i(p)`` for every barrier, shape ``(..., nb)``.

    Parameters
    ----------
    barriers : sequence of Barrier
        The obstacles.
    p : numpy.ndarray
        Positions ``(..., m)``.

    Returns
    -------
    numpy.ndarray
        Barrier values.
    """
    return np.stack([np.asarray(b.value(p)) for b in barriers], axis=-1)


def simulate(plant: Plant, generator: HapticGenerator, operator: SimulatedOperator,
             device: DeviceProfile, barriers: Sequence[Barrier], duration: float, *,
             start_position: ArrayLike, start_velocity: ArrayLike,
             disturbance: Disturbance | None = None,
             on_control: Callable[[ControlStep], None] | None = None,
             on_servo: Callable[[float, FloatArray, FloatArray, bool], None] | None = None,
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
    generator.reset()
    operator.reset()
    plant.reset(start_position, start_velocity)
    m = operator.dim
    records: dict[str, list] = {name: [] for name in (
        "t", "p", "v", "x2d", "u_ref", "u_cbf", "F_ref", "F", "energy", "h", "d_m", "force_n")}
    servo_t = np.empty(steps * ticks)
    servo_p = np.empty((steps * ticks, m))
    servo_d = np.empty((steps * ticks, m))
    servo_f = np.empty((steps * ticks, m))
    servo_contact = np.zeros(steps * ticks, dtype=bool)
    d = operator.d.copy()
    for i in range(steps):
        t = i * dt
        p = plant.position.copy()
        v = plant.velocity.copy()
        x2d = device.commanded_velocity(d)
        F = generator.step(p, v, x2d)
        F_ref = generator.reference_force
        u_ref = (x2d - v) / dt
        force_n = device.device_force(F)
        step = ControlStep(t=t, p=p, v=v, x2d=x2d, u_ref=u_ref, u_cbf=u_ref + F_ref,
                           F_ref=F_ref, F=F, energy=float(generator.energy),
                           h=barrier_values(barriers, p), d_m=d.copy(), force_n=force_n)
        for name in records:
            records[name].append(getattr(step, name))
        if on_control is not None:
            on_control(step)
        for j in range(ticks):
            tick_t = t + j * servo
            w = disturbance(tick_t) if disturbance is not None else None
            plant.step(u_ref, servo, w)
            d = operator.step(force_n)
            index = i * ticks + j
            servo_t[index] = tick_t + servo
            servo_p[index] = plant.position
            servo_d[index] = d
            servo_f[index] = force_n
            contact = bool(getattr(plant, "in_contact", False))
            servo_contact[index] = contact
            if on_servo is not None:
                on_servo(tick_t + servo, d, force_n, contact)
    arrays = {name: np.array(values) for name, values in records.items()}
    return SimulationResult(dt=dt, servo_t=servo_t, servo_p=servo_p, servo_d_m=servo_d,
                            servo_force_n=servo_f, servo_contact=servo_contact,
                            final_p=plant.position.copy(),
                            final_v=plant.velocity.copy(), **arrays)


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
        final_p=flight.final_p, final_v=flight.final_v)
