r"""The batch simulator: many closed loops (plant, operator, device, law) at once.

The same loop as :func:`~safeteleop.loop.simulation.simulate`, for ``N`` loops
together, one per operator of an
:class:`~safeteleop.loop.population.OperatorPopulation` (each with its own hand,
reaction, force scale ``c_F`` and smoothstep intention): at each control instant the
station's rules for every loop at once (the device map, the watchdogs' verdict on the
UAV state, :func:`~safeteleop.loop.station.law_or_safe_state` with the law's generator
stepping every loop in one call, the command at the UAV, the device force and its
output segment — each the function the single loop calls), then
:func:`~safeteleop.loop.batch.kernels.advance` moves every hand and plant through the
period's servo ticks. A loop of the batch and ``simulate`` of the same operator give
the same trajectory (tested).

Per loop the batch keeps running sums, not histories (10⁶ loops fit): force and
input energy, the L2 margin, largest force, smallest barrier value, RMS(F − F_ref),
and the velocity's spread over the final window. **Stability criterion**: a run
is *unbounded* if its state leaves every bound (non-finite, or a speed above
three times the device's largest command), and *oscillating* if, over the final
``window_s`` seconds — where every intention profile holds a constant command —
the velocity's RMS deviation from its mean exceeds ``oscillation_tol`` (0.1 m/s):
a person holding still (or holding a steady push) should not be shaken. A run
is *bounded* when it is neither.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike

from safeteleop.law.authority import Authority
from safeteleop.law.cbf.barriers import Barrier, barrier_values
from safeteleop.law.cbf.filter import DEFAULT_K
from safeteleop.law.projection.l2_gain import l2_bound
from safeteleop.law.projection.storage import storage
from safeteleop.law.registry import Law
from safeteleop.loop.batch.kernels import advance, energies
from safeteleop.loop.channel import LINKS, ChannelModel, schedule
from safeteleop.loop.device import (
    DeviceProfile,
    begin_segments,
    commanded_velocities,
    device_forces,
    end_segments,
)
from safeteleop.loop.faults import FaultPolicy, signal_faults
from safeteleop.loop.operator import (
    Nudge,
    hand_transitions,
    small_gain_number,
    smoothstep_weights,
)
from safeteleop.loop.population import OperatorPopulation
from safeteleop.loop.station import command_at_uav, law_or_safe_state, uav_acceleration
from safeteleop.validation import FloatArray, finite_rows


class _Network:
    """The state and command links of every loop (:mod:`safeteleop.loop.channel`).

    Rings of what was sent hold what the receivers read: the newest packet each loop
    has received by now, whether one has arrived at all, and its age.
    """

    def __init__(
        self, channel: ChannelModel, steps: int, dt: float, N: int, m: int, loops: ArrayLike | None
    ) -> None:
        indices = np.arange(N) if loops is None else np.asarray(loops, dtype=np.int64)
        if indices.shape != (N,):
            raise ValueError(
                f"loops must have one stream index per loop ({N}), got shape {indices.shape}"
            )
        self.links = {name: schedule(channel, name, steps, dt, indices) for name in LINKS}
        self.R = max(link.lag for link in self.links.values()) + 1
        self.rows = np.arange(N)
        self.sent = {
            "p": np.empty((self.R, N, m)),
            "v": np.empty((self.R, N, m)),
            "x2d": np.empty((self.R, N, m)),
        }
        self.lost = sum(link.lost for link in self.links.values())

    def _receive(
        self,
        link: str,
        i: int,
        t: float,
        *names: str,
    ) -> tuple[list[FloatArray], np.ndarray, FloatArray]:
        schedule_ = self.links[link]
        held = schedule_.held[i]
        slot = np.maximum(held, 0) % self.R
        return (
            [self.sent[name][slot, self.rows] for name in names],
            held >= 0,
            t - schedule_.arrival_s[i],
        )

    def state(
        self,
        i: int,
        t: float,
        P: FloatArray,
        V: FloatArray,
    ) -> tuple[FloatArray, FloatArray, np.ndarray, FloatArray]:
        """Send the state of step ``i``; return the newest received, arrived and age."""
        self.sent["p"][i % self.R] = P
        self.sent["v"][i % self.R] = V
        (p, v), arrived, age = self._receive("state", i, t, "p", "v")
        return p, v, arrived, age

    def command(
        self,
        i: int,
        t: float,
        sent: FloatArray,
    ) -> tuple[FloatArray, np.ndarray, FloatArray]:
        """Send the command of step ``i``; return the newest received, arrived and age."""
        self.sent["x2d"][i % self.R] = sent
        (x2d,), arrived, age = self._receive("command", i, t, "x2d")
        return x2d, arrived, age


@dataclass
class _Output:
    """Every loop's device output stage, as :class:`~safeteleop.loop.device.ForceOutput`.

    The segments of the last ``H`` periods are kept in a ring, for the delayed reactions.
    """

    limited: FloatArray
    gain: FloatArray
    target: FloatArray
    start: FloatArray
    delta: FloatArray
    rate: FloatArray
    gain0: FloatArray
    slope: FloatArray

    @classmethod
    def off(cls, N: int, H: int, m: int) -> _Output:
        """Return ``N`` outputs, off, with a ring of ``H`` segments."""
        return cls(
            limited=np.zeros((N, m)),
            gain=np.zeros(N),
            target=np.zeros((N, m)),
            start=np.zeros((H, N, m)),
            delta=np.zeros((H, N, m)),
            rate=np.full((H, N), np.inf),
            gain0=np.zeros((H, N)),
            slope=np.zeros((H, N)),
        )

    def hold(
        self, force_n: FloatArray, enabled: np.ndarray, slot: int, device: DeviceProfile, ticks: int
    ) -> None:
        """Start every loop's segment in ``slot`` and move the state to its end."""
        servo = device.servo_period
        views = (
            self.start[slot],
            self.delta[slot],
            self.rate[slot],
            self.gain0[slot],
            self.slope[slot],
        )
        begin_segments(
            force_n,
            enabled,
            enabled,
            device.peak_force_n,
            self.limited,
            self.gain,
            self.target,
            device.force_rate_n_per_s * servo,
            servo / device.force_ramp_s,
            *views,
        )
        end_segments(*views, ticks, self.limited, self.gain)


#: The distance from an obstacle (m, of the airframe) at which a flight towards it has
#: reached its goal (``BatchResult.time_to_goal_s``).
GOAL_DISTANCE_M = 0.5


@dataclass
class BatchResult:
    """Per-loop outcome of a batch (arrays of shape ``(N,)`` unless noted).

    Attributes
    ----------
    force_energy, input_energy : numpy.ndarray
        ``∫‖F‖²dt`` and ``∫‖x2d‖²dt``.
    bound, margin : numpy.ndarray
        The L2 bound and its margin (bound − force energy; negative: violated).
    max_force, min_distance_m, rms_force_error : numpy.ndarray
        Largest ``‖F‖`` (m/s²), smallest barrier value (m), RMS(F − F_ref) (m/s²).
    collided : numpy.ndarray
        Whether a barrier value went negative.
    oscillation, oscillating, unbounded : numpy.ndarray
        The final window's RMS velocity deviation (m/s) and the two ways of not being
        bounded (see the module docstring).
    gamma_h, small_gain : numpy.ndarray
        Each operator's ``γ_h`` and ``c_F γ_h / k`` (inf for a law without a guarantee).
    steps : int
        Control steps flown.
    paused_fraction, stale_state, stale_command, lost : numpy.ndarray
        Fraction of steps in the safe state, stale-state and stale-command onsets,
        packets lost.
    override_energy : numpy.ndarray
        ``∫‖u_uav − u_ref‖²dt``, (m/s²)² s: how much the CBF changed what the person
        commanded (zero with the person in authority).
    time_to_goal_s : numpy.ndarray
        When the airframe first came within :data:`GOAL_DISTANCE_M` of an obstacle, s
        (NaN: never): how soon the person reached the obstacle they flew towards.
    max_debt : numpy.ndarray
        The largest debt of the L2 law's tank, ``max(0, −E)`` (shared autonomy only:
        where the L2 ball was empty, docs/theory/shared_autonomy.md).
    trajectories : dict
        ``p``, ``v``, ``x2d`` (the person's command as the law saw it), ``F``, ``F_ref``
        and ``command`` (what the UAV flies) at the control rate,
        ``(steps, len(record), m)``, for the recorded loops only.
    """

    force_energy: FloatArray
    input_energy: FloatArray
    bound: FloatArray
    margin: FloatArray
    max_force: FloatArray
    min_distance_m: FloatArray
    collided: np.ndarray
    rms_force_error: FloatArray
    oscillation: FloatArray
    unbounded: np.ndarray
    oscillating: np.ndarray
    gamma_h: FloatArray
    small_gain: FloatArray
    steps: int
    paused_fraction: FloatArray = field(default_factory=lambda: np.zeros(0))
    stale_state: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    stale_command: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    lost: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    override_energy: FloatArray = field(default_factory=lambda: np.zeros(0))
    max_debt: FloatArray = field(default_factory=lambda: np.zeros(0))
    time_to_goal_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    trajectories: dict[str, FloatArray] = field(default_factory=dict)

    @property
    def bounded(self) -> np.ndarray:
        """Neither unbounded nor oscillating."""
        return ~(self.unbounded | self.oscillating)

    def select(self, index: np.ndarray) -> BatchResult:
        """Return the result of loops ``index`` (the recorded trajectories as they are)."""
        N = self.force_energy.shape[0]
        picked = {
            spec.name: value[index]
            if isinstance(value, np.ndarray) and value.shape[:1] == (N,)
            else value
            for spec in fields(self)
            for value in (getattr(self, spec.name),)
        }
        return BatchResult(**picked)


class _Hands:
    """Every operator's hand at the servo rate: state, discretisation, reaction, plan."""

    def __init__(
        self,
        population: OperatorPopulation,
        device: DeviceProfile,
        nudge: Nudge | None,
        pushed: np.ndarray,
    ) -> None:
        servo = device.servo_period
        self.population = population
        self.servo = servo
        self.phi, self.gamma = hand_transitions(
            population.mass_kg, population.damping_ns_per_m, population.stiffness_n_per_m, servo
        )
        self.delay = np.rint(population.reaction_delay_s / servo).astype(np.int64)
        self.plan = np.ascontiguousarray(population.plan_displacement_m)
        self.D = self.plan[:, 0, :].copy()
        self.Ddot = np.zeros_like(self.D)
        self.limit = device.workspace(population.dim)
        # No push: None, for which the servo kernel is compiled without the push's code.
        self.nudge = nudge.ticks(servo) if nudge is not None else None
        self.pushed = pushed if nudge is not None else None

    def advance(
        self,
        tick0: int,
        ticks: int,
        P: FloatArray,
        V: FloatArray,
        u_ref: FloatArray,
        output: _Output,
    ) -> None:
        """Move every hand and plant ``ticks`` servo ticks from tick ``tick0``."""
        segment, easing = smoothstep_weights(
            self.population.plan_times, (tick0 + np.arange(ticks)) * self.servo
        )
        advance(
            tick0,
            self.servo,
            P,
            V,
            u_ref,
            self.D,
            self.Ddot,
            output.start,
            output.delta,
            output.rate,
            output.gain0,
            output.slope,
            ticks,
            self.phi,
            self.gamma,
            self.population.stiffness_n_per_m,
            self.population.reaction_gain_m_per_n,
            self.delay,
            self.plan,
            self.limit,
            segment,
            easing,
            self.nudge,
            self.pushed,
        )


class _Tally:
    """Per-loop running sums of a batch (no histories), and the recorded loops' traces."""

    def __init__(self, N: int, m: int, steps: int, window: int, record: Sequence[int]) -> None:
        self.steps = steps
        self.window = window
        self.record = list(record)
        self.force_energy = np.zeros(N)
        self.input_energy = np.zeros(N)
        self.error_energy = np.zeros(N)
        self.max_force = np.zeros(N)
        self.min_h = np.full(N, np.inf)
        self.unbounded = np.zeros(N, dtype=bool)
        self.paused_steps = np.zeros(N, dtype=np.int64)
        self.onsets = {
            "stale_state": np.zeros(N, dtype=np.int64),
            "stale_command": np.zeros(N, dtype=np.int64),
        }
        self._was = {name: np.zeros(N, dtype=bool) for name in self.onsets}
        self.v_sum = np.zeros((N, m))
        self.v_sq = np.zeros(N)
        self.traces: dict[str, list[FloatArray]] = {
            name: [] for name in ("p", "v", "x2d", "F", "F_ref", "command")
        }
        self.override_energy = np.zeros(N)
        self.max_debt = np.zeros(N)
        self.time_to_goal = np.full(N, np.nan)

    def fault(self, name: str, active: np.ndarray) -> None:
        """Count the onsets of fault ``name`` (``active`` now, not at the last step)."""
        self.onsets[name] += active & ~self._was[name]
        self._was[name] = active

    def control(
        self,
        i: int,
        dt: float,
        h: FloatArray,
        enabled: np.ndarray,
        signals: dict[str, FloatArray],
        tank: FloatArray | None,
    ) -> None:
        """Add control step ``i``: its energies, distances, pauses and recorded signals."""
        energies(
            signals["F"],
            signals["F_ref"],
            signals["x2d"],
            dt,
            self.force_energy,
            self.input_energy,
            self.error_energy,
            self.max_force,
        )
        if tank is not None:  # shared autonomy: the override and the tank's debt
            override = signals["command"] - signals["x2d"]  # dt·(u_uav − u_ref)
            self.override_energy += np.einsum("ij,ij->i", override, override) / dt
            np.maximum(self.max_debt, -tank, out=self.max_debt)
        for column in range(h.shape[1]):  # h.min(axis=1), without NumPy's slow short axis
            np.minimum(self.min_h, h[:, column], out=self.min_h)
        arrived = np.isnan(self.time_to_goal) & (self.min_h <= GOAL_DISTANCE_M)
        self.time_to_goal[arrived] = i * dt
        self.paused_steps += ~enabled
        if i >= self.steps - self.window:
            V = signals["v"]
            self.v_sum += V
            self.v_sq += np.einsum("ij,ij->i", V, V)
        if self.record:
            for name, value in signals.items():
                self.traces[name].append(value[self.record].copy())

    def servo(self, V: FloatArray, speed_limit: float) -> None:
        """Note the loops whose speed left every bound over the period (NaN included)."""
        self.unbounded |= ~(np.einsum("ij,ij->i", V, V) <= speed_limit**2)

    def oscillation(self) -> FloatArray:
        """RMS deviation of the velocity from its mean over the final window, m/s."""
        mean = self.v_sum / self.window
        return np.sqrt(np.maximum(self.v_sq / self.window - np.sum(mean * mean, axis=1), 0.0))


def simulate_batch(
    law: Law,
    barriers: Sequence[Barrier],
    population: OperatorPopulation,
    device: DeviceProfile,
    duration: float,
    *,
    dt: float,
    K: Sequence[float] = DEFAULT_K,
    start_position: ArrayLike,
    start_velocity: ArrayLike | None = None,
    channel: ChannelModel | None = None,
    faults: FaultPolicy | None = None,
    loops: ArrayLike | None = None,
    window_s: float = 2.0,
    oscillation_tol: float = 0.1,
    record: Sequence[int] = (),
    gains: bool = True,
    nudge: Nudge | None = None,
    pushed: ArrayLike | None = None,
    observe: Callable[[int, dict[str, FloatArray]], None] | None = None,
) -> BatchResult:
    """Fly ``N`` closed loops of one force law, one per operator of ``population``.

    The same arguments, in the same order, as :func:`~safeteleop.loop.simulation.simulate`,
    with a population in place of one plant and one operator (every plant is the
    double integrator).

    Parameters
    ----------
    law : Law
        The force law (one generator steps every loop).
    barriers : sequence of Barrier
        Obstacles.
    population : OperatorPopulation
        The operators (and their device force scales).
    device : DeviceProfile
        Device map, peak force, workspace, servo rate (``force_scale`` is the population's).
    duration : float
        Flight time, s.
    dt : float
        Control period, s.
    K : pair of float
        CBF gains.
    start_position : sequence of float
        Start of every loop, m.
    start_velocity : sequence of float, optional
        Start velocity (default rest), m/s.
    channel : ChannelModel, optional
        The network on the UAV state and command links (default: ideal).
    faults : FaultPolicy, optional
        Watchdog timeouts (default :class:`~safeteleop.loop.faults.FaultPolicy`).
    loops : array_like of int, optional
        Channel stream index of each loop (default ``0 … N−1``); loop ``i`` with
        stream ``s`` sees the packet fates of :func:`~safeteleop.loop.simulation.simulate`
        with ``loop=s``.
    window_s : float
        Final window over which oscillation is measured, s.
    oscillation_tol : float
        RMS velocity deviation (m/s) above which a run is oscillating.
    record : sequence of int
        Loops whose control-rate trajectories are kept.
    gains : bool
        Compute each operator's ``γ_h`` and small-gain number (NaN otherwise).
    nudge : Nudge, optional
        A push on the stylus (:class:`~safeteleop.loop.operator.SimulatedOperator`'s).
    pushed : array_like of bool, optional
        The loops that feel ``nudge`` (default: every loop, when there is one).
    observe : callable, optional
        Called at every control step ``i`` with the step's ``p``, ``v``, ``x2d``, ``F``,
        ``F_ref`` and ``command`` of every loop (views: copy what you keep).

    Returns
    -------
    BatchResult
        Per-loop metrics.
    """
    N, m = population.size, population.dim
    period_ticks = device.ticks_per(dt)
    steps = round(duration / dt)
    generator = law.create(barriers, dt, K, command_limit=device.max_command_speed(m))
    P = np.tile(np.asarray(start_position, dtype=float), (N, 1))
    V = (
        np.zeros((N, m))
        if start_velocity is None
        else np.tile(start_velocity, (N, 1)).astype(float)
    )
    V0 = V.copy()
    if nudge is not None and len(nudge.force_n) != m:
        raise ValueError(f"nudge.force_n must have {m} entries, got {len(nudge.force_n)}")
    felt = np.ones(N) if pushed is None else np.asarray(pushed, dtype=bool).astype(np.float64)
    if felt.shape != (N,):
        raise ValueError(f"pushed must have one flag per loop ({N}), got shape {felt.shape}")
    hands = _Hands(population, device, nudge, felt if nudge is not None else np.zeros(N))
    output = _Output.off(N, int(hands.delay.max()) // period_ticks + 2, m)
    policy = faults or FaultPolicy()
    network = (
        _Network(channel, steps, dt, N, m, loops)
        if channel is not None and not channel.ideal
        else None
    )
    tally = _Tally(N, m, steps, max(1, round(window_s / dt)), record)
    shared = law.authority is Authority.SHARED
    speed_limit = 3.0 * float(np.max(device.max_speed(m)))
    x2d = np.empty((N, m))
    held = np.empty((N, m))
    for i in range(steps):
        t = i * dt
        commanded_velocities(hands.D, device.velocity_gain, device.dead_zone_m, hands.limit, x2d)
        # The station (station.Station, for every loop): the newest state received and
        # the watchdogs' verdict on it (the operator's input is always fresh here).
        if network is None:
            Pr, Vr, arrived, age = P, V, np.ones(N, dtype=bool), np.zeros(N)
        else:
            Pr, Vr, arrived, age = network.state(i, t, P, V)
        stale, nonfinite = signal_faults(arrived, age, finite_rows(Pr, Vr), policy.stale_state_s)
        enabled = arrived & ~stale & ~nonfinite
        tally.fault("stale_state", stale)
        F, F_ref, x2d_law, sent = law_or_safe_state(generator, enabled, Pr, Vr, x2d)
        command = sent
        if network is not None:  # the UAV's side of the command link
            command, stale_command = command_at_uav(*network.command(i, t, sent), policy)
            tally.fault("stale_command", stale_command)
        u_ref = uav_acceleration(command, V, dt)
        device_forces(F, population.force_scale, device.peak_force_n, held)
        output.hold(held, enabled, i % output.rate.shape[0], device, period_ticks)
        signals = {"p": P, "v": V, "x2d": x2d_law, "F": F, "F_ref": F_ref, "command": sent}
        # With the person in authority the UAV flies x2d: no override, no debt to follow.
        tally.control(
            i,
            dt,
            barrier_values(barriers, P),
            enabled,
            signals,
            generator.energy if shared else None,
        )
        if observe is not None:
            observe(i, signals)
        hands.advance(i * period_ticks, period_ticks, P, V, u_ref, output)
        tally.servo(V, speed_limit)
    bound = l2_bound(tally.input_energy, law.k, storage(V0, law.storage_scale(dt)), law.E0)
    oscillation = tally.oscillation()
    gamma_h = population.l2_gain(device) if gains else np.full(N, np.nan)
    return BatchResult(
        force_energy=tally.force_energy,
        input_energy=tally.input_energy,
        bound=bound,
        margin=bound - tally.force_energy,
        max_force=tally.max_force,
        min_distance_m=tally.min_h,
        collided=tally.min_h < 0.0,
        rms_force_error=np.sqrt(tally.error_energy / (steps * dt)),
        oscillation=oscillation,
        unbounded=tally.unbounded,
        oscillating=oscillation > oscillation_tol,
        gamma_h=gamma_h,
        small_gain=(
            small_gain_number(population.force_scale, gamma_h, law.k)
            if law.projected
            else np.full(N, np.inf)
        ),
        steps=steps,
        paused_fraction=tally.paused_steps / steps,
        **tally.onsets,
        lost=(np.asarray(network.lost) if network is not None else np.zeros(N, dtype=np.int64)),
        override_energy=tally.override_energy,
        max_debt=tally.max_debt,
        time_to_goal_s=tally.time_to_goal,
        trajectories={name: np.array(values) for name, values in tally.traces.items()}
        if tally.record
        else {},
    )
