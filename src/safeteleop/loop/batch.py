r"""Batch simulation: many closed loops (plant, operator, device, generator) at once.

The same loop as :func:`safeteleop.loop.simulation.simulate` — operator, device and
double-integrator plant at the servo rate, generator at ``1/dt`` with the force
held — advanced for ``N`` loops together: the generator's compiled batch kernel
steps every loop's force in one call, and one compiled kernel (parallel over
loops) advances every hand and plant through the servo ticks of a period. Each
loop has its own operator (hand ``M, B, K_h``, reaction ``G_v, τ``, force scale
``c_F``) and its own intention, a keyframe plan with smoothstep segments
(:class:`~safeteleop.loop.operator.IntentionPlan` with ``interpolation="smoothstep"``),
so a loop of the batch and :func:`~safeteleop.loop.simulation.simulate` of the same
operator give the same trajectory.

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

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.barriers import Barrier
from safeteleop.law.registry import Law
from safeteleop.law.storage import storage
from safeteleop.loop.channel import LINKS, ChannelModel, schedule
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.faults import FaultPolicy, is_stale
from safeteleop.loop.operator import IntentionPlan, OperatorModel
from safeteleop.loop.simulation import barrier_values
from safeteleop.validation import FloatArray

PROFILES = ("approach_retreat", "held_push")


@dataclass(frozen=True)
class OperatorPopulation:
    """``N`` simulated operators: hands, reactions, force scales and intentions.

    Attributes
    ----------
    mass_kg, damping_ns_per_m, stiffness_n_per_m : numpy.ndarray
        ``(N,)`` hand parameters.
    reaction_gain_m_per_n, reaction_delay_s : numpy.ndarray
        ``(N,)`` voluntary reaction ``G_v`` and ``τ``.
    force_scale : numpy.ndarray
        ``(N,)`` ``c_F`` of each operator's device, N/(m/s²).
    plan_times : numpy.ndarray
        ``(K,)`` keyframe times shared by every plan, s.
    plan_displacement_m : numpy.ndarray
        ``(N, K, m)`` intended stylus displacement at each keyframe, m.
    profile : str
        How the intentions were drawn.
    """

    mass_kg: FloatArray
    damping_ns_per_m: FloatArray
    stiffness_n_per_m: FloatArray
    reaction_gain_m_per_n: FloatArray
    reaction_delay_s: FloatArray
    force_scale: FloatArray
    plan_times: FloatArray
    plan_displacement_m: FloatArray
    profile: str = "custom"

    def __post_init__(self) -> None:
        n = self.mass_kg.shape[0]
        for name in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m",
                     "reaction_gain_m_per_n", "reaction_delay_s", "force_scale"):
            values = getattr(self, name)
            if values.shape != (n,) or not np.all(np.isfinite(values)):
                raise ValueError(f"{name} must be {n} finite values, got shape {values.shape}")
        for name in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m", "force_scale"):
            if np.any(getattr(self, name) <= 0):
                raise ValueError(f"{name} must be > 0 for every operator")
        if np.any(self.reaction_gain_m_per_n < 0) or np.any(self.reaction_delay_s < 0):
            raise ValueError("reaction_gain_m_per_n and reaction_delay_s must be >= 0")
        if self.plan_displacement_m.shape[:2] != (n, self.plan_times.shape[0]):
            raise ValueError(
                f"plan_displacement_m must be (N, K, m) = ({n}, {self.plan_times.shape[0]}, m),"
                f" got {self.plan_displacement_m.shape}")
        steps = np.diff(self.plan_times)
        if steps.size == 0 or np.any(steps <= 0) or np.ptp(steps) > 1e-9 * steps[0]:
            raise ValueError("plan_times must be a uniform, increasing grid")

    @property
    def size(self) -> int:
        """Number of operators ``N``."""
        return int(self.mass_kg.shape[0])

    @property
    def dim(self) -> int:
        """Displacement dimension ``m``."""
        return int(self.plan_displacement_m.shape[2])

    def model(self, i: int) -> OperatorModel:
        """Return operator ``i`` as a single :class:`OperatorModel`.

        Parameters
        ----------
        i : int
            Index.

        Returns
        -------
        OperatorModel
            The hand and reaction of operator ``i``.
        """
        return OperatorModel(float(self.mass_kg[i]), float(self.damping_ns_per_m[i]),
                             float(self.stiffness_n_per_m[i]),
                             float(self.reaction_gain_m_per_n[i]),
                             float(self.reaction_delay_s[i]))

    def plan(self, i: int) -> IntentionPlan:
        """Return operator ``i``'s intention as an :class:`IntentionPlan`.

        Parameters
        ----------
        i : int
            Index.

        Returns
        -------
        IntentionPlan
            Smoothstep plan.
        """
        return IntentionPlan(self.plan_times, self.plan_displacement_m[i], "smoothstep")

    def select(self, index: np.ndarray | slice) -> OperatorPopulation:
        """Return the sub-population ``index``.

        Parameters
        ----------
        index : numpy.ndarray or slice
            Which operators.

        Returns
        -------
        OperatorPopulation
            The subset.
        """
        return OperatorPopulation(
            self.mass_kg[index], self.damping_ns_per_m[index], self.stiffness_n_per_m[index],
            self.reaction_gain_m_per_n[index], self.reaction_delay_s[index],
            self.force_scale[index], self.plan_times, self.plan_displacement_m[index],
            self.profile)

    def l2_gain(self, device: DeviceProfile) -> FloatArray:
        """Return each operator's ``γ_h`` ((m/s)/N), as :meth:`OperatorModel.l2_gain`.

        Parameters
        ----------
        device : DeviceProfile
            Supplies the velocity gain.

        Returns
        -------
        numpy.ndarray
            ``(N,)`` gains.
        """
        # Frequencies relative to each operator's natural frequency: 0, then 1e-3…1e2.
        grid = np.concatenate([[0.0], np.geomspace(1e-3, 1e2, 400)])
        peaks = np.empty(self.size)
        _peak_gains(self.mass_kg, self.damping_ns_per_m, self.stiffness_n_per_m,
                    self.reaction_gain_m_per_n, self.reaction_delay_s, grid, peaks)
        return device.velocity_gain * peaks


def _segments(rng: np.random.Generator, duration: float, grid: float, profile: str,
              max_speed: float) -> np.ndarray:
    """Intended commanded speed towards the obstacle at each keyframe (m/s)."""
    count = round(duration / grid) + 1
    speeds = np.zeros(count)
    hold_tail = math.ceil(3.0 / grid) + 1  # every plan ends with ≥ 3 s constant
    position = 0.0
    k = 2  # start at rest
    if profile == "held_push":
        approach = rng.uniform(0.6, 1.0) * max_speed
        target = rng.uniform(3.0, 3.6)
        while k < count - hold_tail and position < target:
            speeds[k] = approach
            position += approach * grid
            k += 1
        push = rng.uniform(0.15, 0.6) * max_speed  # keep pushing towards the wall
        speeds[k:] = push
        return speeds
    while k < count - hold_tail:
        target = rng.uniform(3.0, 4.3)
        speed = rng.uniform(0.4, 1.0) * max_speed
        while k < count - hold_tail and position < target:
            speeds[k] = speed
            position += speed * grid
            k += 1
        k += int(rng.integers(1, 4))  # hold
        back = rng.uniform(0.4, 0.9) * max_speed
        goal = rng.uniform(0.5, 2.0)
        while k < count - hold_tail and position > goal:
            speeds[k] = -back
            position -= back * grid
            k += 1
        k += int(rng.integers(1, 3))
    return speeds


def sample_population(n: int, seed: int, *, device: DeviceProfile, duration: float,
                      direction: ArrayLike = (0.0, 1.0), profile: str = "approach_retreat",
                      mass_kg: tuple[float, float] = (0.3, 1.0),
                      damping_ns_per_m: tuple[float, float] = (3.0, 12.0),
                      stiffness_n_per_m: tuple[float, float] = (50.0, 400.0),
                      reaction_gain_m_per_n: tuple[float, float] = (0.0, 0.15),
                      reaction_delay_s: tuple[float, float] = (0.1, 0.3),
                      force_scale: tuple[float, float] = (0.1, 0.6),
                      plan_step_s: float = 0.5) -> OperatorPopulation:
    """Draw ``n`` random operators (uniform in each range) and their intentions.

    Parameters
    ----------
    n : int
        Population size.
    seed : int
        Seed of the generator (the same seed gives the same population).
    device : DeviceProfile
        Maps intended velocities to stylus displacements.
    duration : float
        Length of the intentions, s.
    direction : sequence of float
        Unit direction towards the obstacle (the intention moves along it).
    profile : {"approach_retreat", "held_push"}
        Random approaches to and retreats from the obstacle, or one approach followed by
        a steady push against it.
    mass_kg, damping_ns_per_m, stiffness_n_per_m, reaction_gain_m_per_n, reaction_delay_s,
    force_scale : tuple of float
        ``(low, high)`` ranges.
    plan_step_s : float
        Keyframe spacing, s.

    Returns
    -------
    OperatorPopulation
        The operators.
    """
    if profile not in PROFILES:
        raise ValueError(f"profile must be one of {list(PROFILES)}, got {profile!r}")
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n!r}")
    rng = np.random.default_rng(seed)
    unit = validation.vectors("direction", direction)
    unit = unit / np.linalg.norm(unit)
    m = unit.shape[0]
    times = np.arange(round(duration / plan_step_s) + 1) * plan_step_s
    max_speed = float(np.min(device.max_speed(m)[np.abs(unit) > 0]))
    speeds = np.stack([_segments(rng, duration, plan_step_s, profile, max_speed)
                       for _ in range(n)])
    velocity = speeds[..., None] * unit
    displacement = device.displacement_for(velocity)

    def draw(bounds: tuple[float, float]) -> FloatArray:
        return rng.uniform(bounds[0], bounds[1], n)

    return OperatorPopulation(draw(mass_kg), draw(damping_ns_per_m), draw(stiffness_n_per_m),
                              draw(reaction_gain_m_per_n), draw(reaction_delay_s),
                              draw(force_scale), times.astype(np.float64),
                              np.asarray(displacement, dtype=np.float64), profile)


_CHUNK = 256


@njit(cache=True, error_model="numpy")
def _hands(start, size, tick0, period_ticks, delay, stiffness, reaction, phi,
           gamma):  # pragma: no cover - compiled
    """Per-loop constants of a chunk: the delayed tick, where it switches period, the hand."""
    first = np.empty(size, dtype=np.int64)
    switch = np.empty(size, dtype=np.int64)
    stiff = np.empty(size)
    react = np.empty(size)
    f00 = np.empty(size)
    f01 = np.empty(size)
    f10 = np.empty(size)
    f11 = np.empty(size)
    g0 = np.empty(size)
    g1 = np.empty(size)
    for i in range(size):
        n = start + i
        first[i] = tick0 - delay[n]
        switch[i] = (first[i] // period_ticks + 1) * period_ticks - first[i]
        stiff[i] = stiffness[n]
        react[i] = reaction[n]
        f00[i], f01[i] = phi[n, 0, 0], phi[n, 0, 1]
        f10[i], f11[i] = phi[n, 1, 0], phi[n, 1, 1]
        g0[i], g1[i] = gamma[n, 0], gamma[n, 1]
    return first, switch, stiff, react, f00, f01, f10, f11, g0, g1


@njit(cache=True, error_model="numpy", inline="always")
def _hand(d, d_dot, target, delayed, felt, stiff, react, f00, f01, f10, f11, g0, g1,
          lim):  # pragma: no cover - compiled
    """One servo tick of the hand (exact ZOH), stopped at the workspace face ``±lim``."""
    drive = stiff * (target + react * delayed) + felt
    d_next = f00 * d + f01 * d_dot + g0 * drive
    rate = f10 * d + f11 * d_dot + g1 * drive
    if d_next > lim or d_next < -lim:
        return min(max(d_next, -lim), lim), 0.0
    return d_next, rate


@njit(cache=True, error_model="numpy", inline="always")
def _limit_and_ramp(clock, rate, gain, slope):  # pragma: no cover - compiled
    """``(α, g)`` of a device-output segment after ``clock`` ticks (``device.ForceSegment``)."""
    alpha = min(1.0, clock * rate)
    g = min(1.0, max(0.0, gain + slope * clock))
    return alpha, 0.0 if g < 1e-12 else (1.0 if g > 1.0 - 1e-12 else g)


@njit(cache=True, error_model="numpy", inline="always")
def _constant(rate, gain, slope):  # pragma: no cover - compiled
    """Whether a device-output segment is constant: limit and ramp done (or off) at tick 0."""
    on = rate >= 1.0 and gain > 1.0 - 1e-12 and slope >= 0.0
    return on or (gain + slope < 1e-12 and slope <= 0.0)


@njit(cache=True, error_model="numpy", parallel=True)
def _advance(tick0, ticks, h, P, V, U, D, Ddot, seg_start, seg_delta, seg_rate, seg_gain,
             seg_slope, period_ticks, phi, gamma, stiffness, reaction, delay, plan_t0,
             plan_step, plan, limit):  # pragma: no cover - compiled
    """Advance every loop ``ticks`` servo periods (the single loop's operator and plant).

    The felt force is the device's output over this control period (the segment in
    slot ``period % H``: rate limit and ramp, :class:`~safeteleop.loop.device.ForceSegment`);
    the delayed one is the force felt ``delay`` ticks earlier (zero before the start).
    Loops run in chunks, ticks outside and loops inside, so the inner loop is
    vectorised across loops; a chunk whose forces are all constant over their segments
    (the usual case) takes the plain held-force loop.
    """
    N = P.shape[0]
    H = seg_start.shape[1]
    K = plan.shape[1]
    felt_slot = (tick0 // period_ticks) % H
    inverse_step = 1.0 / plan_step
    # The plan segment and its easing at each tick are the same for every loop.
    segment = np.empty(ticks, dtype=np.int64)
    easing = np.empty(ticks)
    for j in range(ticks):
        s = ((tick0 + j) * h - plan_t0) * inverse_step
        if s < 0.0:
            s = 0.0
        k = int(s)
        if k >= K - 1:
            k = K - 2
            w = 1.0
        else:
            w = s - k
        segment[j] = k
        easing[j] = w * w * (3.0 - 2.0 * w)
    chunks = (N + _CHUNK - 1) // _CHUNK
    for c in prange(chunks):
        start = c * _CHUNK
        stop = min(N, start + _CHUNK)
        settled = True
        for n in range(start, stop):
            first = tick0 - delay[n]
            period = first // period_ticks
            for slot in (felt_slot, period % H, (period + 1) % H):
                if not _constant(seg_rate[n, slot], seg_gain[n, slot], seg_slope[n, slot]):
                    settled = False
        if settled:
            _chunk_held(start, stop, tick0, ticks, h, P, V, U, D, Ddot, seg_start, seg_delta,
                        seg_gain, period_ticks, phi, gamma, stiffness, reaction, delay, plan,
                        limit, segment, easing, felt_slot)
        else:
            _chunk_shaped(start, stop, tick0, ticks, h, P, V, U, D, Ddot, seg_start,
                          seg_delta, seg_rate, seg_gain, seg_slope, period_ticks, phi, gamma,
                          stiffness, reaction, delay, plan, limit, segment, easing, felt_slot)


@njit(cache=True, error_model="numpy")
def _chunk_held(start, stop, tick0, ticks, h, P, V, U, D, Ddot, seg_start, seg_delta,
                seg_gain, period_ticks, phi, gamma, stiffness, reaction, delay, plan, limit,
                segment, easing, felt_slot):  # pragma: no cover - compiled
    """Loops ``start:stop`` whose device forces are constant over their segments."""
    m = P.shape[1]
    H = seg_start.shape[1]
    size = stop - start
    before = np.empty(size)
    after = np.empty(size)
    felt = np.empty(size)
    p = np.empty(size)
    v = np.empty(size)
    u = np.empty(size)
    d = np.empty(size)
    d_dot = np.empty(size)
    low = np.empty(size)
    rise = np.empty(size)
    first, switch, stiff, react, f00, f01, f10, f11, g0, g1 = _hands(
        start, size, tick0, period_ticks, delay, stiffness, reaction, phi, gamma)
    for a in range(m):
        for i in range(size):
            n = start + i
            period = first[i] // period_ticks
            b, s_ = period % H, (period + 1) % H
            held_b = seg_start[n, b, a] + seg_delta[n, b, a] if seg_gain[n, b] > 0.5 else 0.0
            before[i] = held_b if first[i] >= 0 else 0.0
            after[i] = (seg_start[n, s_, a] + seg_delta[n, s_, a] if seg_gain[n, s_] > 0.5
                        else 0.0)
            felt[i] = (seg_start[n, felt_slot, a] + seg_delta[n, felt_slot, a]
                       if seg_gain[n, felt_slot] > 0.5 else 0.0)
            p[i] = P[n, a]
            v[i] = V[n, a]
            u[i] = U[n, a]
            d[i] = D[n, a]
            d_dot[i] = Ddot[n, a]
        lim = limit[a]
        current = -1
        for j in range(ticks):
            k = segment[j]
            ease = easing[j]
            if k != current:  # a new plan segment: load its end points
                for i in range(size):
                    low[i] = plan[start + i, k, a]
                    rise[i] = plan[start + i, k + 1, a] - low[i]
                current = k
            for i in range(size):
                # Plant under the held u_ref (exact for the double integrator).
                p[i] = p[i] + v[i] * h + 0.5 * u[i] * h * h
                v[i] = v[i] + u[i] * h
                if j < switch[i]:
                    delayed = before[i]
                elif first[i] + j >= 0:
                    delayed = after[i]
                else:
                    delayed = 0.0
                d[i], d_dot[i] = _hand(d[i], d_dot[i], low[i] + rise[i] * ease, delayed,
                                       felt[i], stiff[i], react[i], f00[i], f01[i], f10[i],
                                       f11[i], g0[i], g1[i], lim)
        for i in range(size):
            n = start + i
            P[n, a] = p[i]
            V[n, a] = v[i]
            D[n, a] = d[i]
            Ddot[n, a] = d_dot[i]


@njit(cache=True, error_model="numpy")
def _chunk_shaped(start, stop, tick0, ticks, h, P, V, U, D, Ddot, seg_start, seg_delta,
                  seg_rate, seg_gain, seg_slope, period_ticks, phi, gamma, stiffness,
                  reaction, delay, plan, limit, segment, easing,
                  felt_slot):  # pragma: no cover - compiled
    """Loops ``start:stop`` with a force still moving (rate limit or ramp at work)."""
    m = P.shape[1]
    H = seg_start.shape[1]
    size = stop - start
    first, switch, stiff, react, f00, f01, f10, f11, g0, g1 = _hands(
        start, size, tick0, period_ticks, delay, stiffness, reaction, phi, gamma)
    offset = np.empty(size)
    b_valid = np.empty(size, dtype=np.bool_)
    b_slot = np.empty(size, dtype=np.int64)
    a_slot = np.empty(size, dtype=np.int64)
    # The three device-output segments a loop reads: this period's (felt) and the
    # two its delayed reaction spans (before / after the switch).
    f_rate = np.empty(size)
    f_gain = np.empty(size)
    f_slope = np.empty(size)
    b_rate = np.empty(size)
    b_gain = np.empty(size)
    b_slope = np.empty(size)
    a_rate = np.empty(size)
    a_gain = np.empty(size)
    a_slope = np.empty(size)
    b_start = np.empty(size)
    b_delta = np.empty(size)
    a_start = np.empty(size)
    a_delta = np.empty(size)
    f_start = np.empty(size)
    f_delta = np.empty(size)
    p = np.empty(size)
    v = np.empty(size)
    u = np.empty(size)
    d = np.empty(size)
    d_dot = np.empty(size)
    low = np.empty(size)
    rise = np.empty(size)
    for i in range(size):
        n = start + i
        period = first[i] // period_ticks
        offset[i] = first[i] - period * period_ticks
        b_valid[i] = first[i] >= 0
        b_slot[i] = period % H
        a_slot[i] = (period + 1) % H
        f_rate[i] = seg_rate[n, felt_slot]
        f_gain[i] = seg_gain[n, felt_slot]
        f_slope[i] = seg_slope[n, felt_slot]
        b_rate[i] = seg_rate[n, b_slot[i]]
        b_gain[i] = seg_gain[n, b_slot[i]]
        b_slope[i] = seg_slope[n, b_slot[i]]
        a_rate[i] = seg_rate[n, a_slot[i]]
        a_gain[i] = seg_gain[n, a_slot[i]]
        a_slope[i] = seg_slope[n, a_slot[i]]
    for a in range(m):
        for i in range(size):
            n = start + i
            b_start[i] = seg_start[n, b_slot[i], a]
            b_delta[i] = seg_delta[n, b_slot[i], a]
            a_start[i] = seg_start[n, a_slot[i], a]
            a_delta[i] = seg_delta[n, a_slot[i], a]
            f_start[i] = seg_start[n, felt_slot, a]
            f_delta[i] = seg_delta[n, felt_slot, a]
            p[i] = P[n, a]
            v[i] = V[n, a]
            u[i] = U[n, a]
            d[i] = D[n, a]
            d_dot[i] = Ddot[n, a]
        lim = limit[a]
        current = -1
        for j in range(ticks):
            k = segment[j]
            ease = easing[j]
            if k != current:  # a new plan segment: load its end points
                for i in range(size):
                    low[i] = plan[start + i, k, a]
                    rise[i] = plan[start + i, k + 1, a] - low[i]
                current = k
            clock = j + 1.0
            for i in range(size):
                # Plant under the held u_ref (exact for the double integrator).
                p[i] = p[i] + v[i] * h + 0.5 * u[i] * h * h
                v[i] = v[i] + u[i] * h
                # The device force at tick k of a segment: g_k (start + delta·α_k)
                # (device.ForceSegment, ramp gain snapped as device.ramp_gain).
                alpha, g = _limit_and_ramp(clock, f_rate[i], f_gain[i], f_slope[i])
                felt = g * (f_start[i] + f_delta[i] * alpha)
                early = j < switch[i]
                past = offset[i] + clock if early else clock - switch[i]
                rate_d = b_rate[i] if early else a_rate[i]
                gain_d = b_gain[i] if early else a_gain[i]
                slope_d = b_slope[i] if early else a_slope[i]
                start_d = b_start[i] if early else a_start[i]
                delta_d = b_delta[i] if early else a_delta[i]
                alpha_d, g_d = _limit_and_ramp(past, rate_d, gain_d, slope_d)
                valid = b_valid[i] if early else first[i] + j >= 0
                delayed = g_d * (start_d + delta_d * alpha_d) if valid else 0.0
                d[i], d_dot[i] = _hand(d[i], d_dot[i], low[i] + rise[i] * ease, delayed,
                                       felt, stiff[i], react[i], f00[i], f01[i], f10[i],
                                       f11[i], g0[i], g1[i], lim)
        for i in range(size):
            n = start + i
            P[n, a] = p[i]
            V[n, a] = v[i]
            D[n, a] = d[i]
            Ddot[n, a] = d_dot[i]


@njit(cache=True, error_model="numpy", parallel=True)
def _peak_gains(mass, damping, stiffness, reaction, delay, grid, out):  # pragma: no cover
    """``sup_ω |K G e^{-jωτ} + 1| / |K − Mω² + jBω|`` per operator: grid, then refined."""
    for n in prange(mass.shape[0]):
        M, B, Kh, G, tau = mass[n], damping[n], stiffness[n], reaction[n], delay[n]
        best_w = 0.0
        best = 0.0
        for i in range(grid.shape[0]):
            w = grid[i] * math.sqrt(Kh / M)
            re = Kh * G * math.cos(w * tau) + 1.0
            im = -Kh * G * math.sin(w * tau)
            den_re = Kh - M * w * w
            den_im = B * w
            value = math.sqrt((re * re + im * im) / (den_re * den_re + den_im * den_im))
            if value > best:
                best = value
                best_w = w
        # Golden-section refinement around the best grid point.
        low = best_w * 0.96
        high = best_w * 1.04 + 1e-9
        for _ in range(40):
            a = high - 0.618033988749895 * (high - low)
            b = low + 0.618033988749895 * (high - low)
            values = np.empty(2)
            for slot, w in enumerate((a, b)):
                re = Kh * G * math.cos(w * tau) + 1.0
                im = -Kh * G * math.sin(w * tau)
                den_re = Kh - M * w * w
                den_im = B * w
                values[slot] = math.sqrt((re * re + im * im)
                                         / (den_re * den_re + den_im * den_im))
            if values[0] > values[1]:
                high = b
            else:
                low = a
            best = max(best, values[0], values[1])
        out[n] = best


def expm_batch(A: FloatArray) -> FloatArray:
    """Return ``exp(A)`` for a stack ``(N, n, n)`` by scaling, Taylor series and squaring.

    Parameters
    ----------
    A : numpy.ndarray
        ``(N, n, n)`` matrices.

    Returns
    -------
    numpy.ndarray
        ``(N, n, n)`` exponentials (to round-off: 18 Taylor terms after scaling to
        a norm below 1/2).
    """
    norm = float(np.max(np.abs(A).sum(axis=-1))) if A.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    scaled = A / 2.0**squarings
    identity = np.broadcast_to(np.eye(A.shape[-1]), A.shape)
    result = identity.copy()
    term = identity.copy()
    for order in range(1, 19):
        term = term @ scaled / order
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


@njit(cache=True, error_model="numpy", parallel=True)
def _command(D, gain, dead_zone, X2D):  # pragma: no cover - compiled
    """``x2d = G d max(0, 1 − δ/‖d‖)`` for every loop (:meth:`DeviceProfile.commanded_velocity`)."""
    N, m = D.shape
    for n in prange(N):
        norm_sq = 0.0
        for a in range(m):
            norm_sq += D[n, a] * D[n, a]
        shrink = max(0.0, 1.0 - dead_zone / max(math.sqrt(norm_sq), 1e-300))
        for a in range(m):
            X2D[n, a] = gain * D[n, a] * shrink


@njit(cache=True, error_model="numpy", parallel=True)
def _bookkeep(F, F_ref, X2D, scale, peak, target, dt, force_energy, input_energy,
              error_energy, max_force):  # pragma: no cover - compiled
    """Write the device force (clamped) into ``target``; add the energies and largest force."""
    N, m = F.shape
    for n in prange(N):
        force_sq = 0.0
        command_sq = 0.0
        error_sq = 0.0
        for a in range(m):
            force_sq += F[n, a] * F[n, a]
            command_sq += X2D[n, a] * X2D[n, a]
            error_sq += (F[n, a] - F_ref[n, a]) ** 2
        norm = math.sqrt(force_sq) * scale[n]
        clamp = min(1.0, peak / max(norm, 1e-300))
        for a in range(m):
            target[n, a] = F[n, a] * scale[n] * clamp
        force_energy[n] += force_sq * dt
        input_energy[n] += command_sq * dt
        error_energy[n] += error_sq * dt
        max_force[n] = max(max_force[n], math.sqrt(force_sq))


class _Network:
    """The state and command links of every loop (:mod:`safeteleop.loop.channel`).

    Rings of what was sent hold what the receivers read from.
    """

    def __init__(self, channel: ChannelModel, steps: int, dt: float, N: int,
                 loops: ArrayLike | None, policy: FaultPolicy) -> None:
        indices = np.arange(N) if loops is None else np.asarray(loops, dtype=np.int64)
        if indices.shape != (N,):
            raise ValueError(f"loops must have one stream index per loop ({N}), "
                             f"got shape {indices.shape}")
        self.links = {name: schedule(channel, name, steps, dt, indices) for name in LINKS}
        self.policy = policy
        R = max(link.lag for link in self.links.values()) + 1
        self.rows = np.arange(N)
        self.sent_p: FloatArray | None = None
        self.R = R
        self.lost = sum(link.lost for link in self.links.values())

    def state(self, i: int, t: float, P: FloatArray, V: FloatArray,
              ) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray]:
        if self.sent_p is None:
            self.sent_p = np.empty((self.R, *P.shape))
            self.sent_v = np.empty((self.R, *P.shape))
            self.sent_x = np.empty((self.R, *P.shape))
        self.sent_p[i % self.R] = P
        self.sent_v[i % self.R] = V
        link = self.links["state"]
        held = link.held[i]
        arrived = held >= 0
        slot = np.maximum(held, 0) % self.R
        stale = arrived & is_stale(t - link.arrival_s[i], self.policy.stale_state_s)
        return self.sent_p[slot, self.rows], self.sent_v[slot, self.rows], arrived, stale

    def command(self, i: int, t: float, sent: FloatArray) -> tuple[FloatArray, np.ndarray]:
        assert self.sent_p is not None
        self.sent_x[i % self.R] = sent
        link = self.links["command"]
        held = link.held[i]
        arrived = held >= 0
        stale = is_stale(t - link.arrival_s[i], self.policy.stale_command_s)
        command = self.sent_x[np.maximum(held, 0) % self.R, self.rows]
        return np.where((arrived & ~stale)[:, None], command, 0.0), arrived & stale


@njit(cache=True, error_model="numpy", parallel=True)
def _output_segments(held, paused, limited, gain, target, step, ramp, ticks, slot, seg_start,
              seg_delta, seg_rate, seg_gain, seg_slope):  # pragma: no cover - compiled
    """:func:`~safeteleop.loop.device.force_segment` and its end state for every loop, in place."""
    N, m = held.shape
    for n in prange(N):
        distance_sq = 0.0
        for a in range(m):
            if not paused[n]:  # paused: keep ramping the last target down
                target[n, a] = held[n, a]
            delta = target[n, a] - limited[n, a]
            seg_start[n, slot, a] = limited[n, a]
            seg_delta[n, slot, a] = delta
            distance_sq += delta * delta
        distance = math.sqrt(distance_sq)
        rate = step / distance if distance > 0.0 else math.inf
        slope = -ramp if paused[n] else ramp
        seg_rate[n, slot] = rate
        seg_gain[n, slot] = gain[n]
        seg_slope[n, slot] = slope
        alpha = min(1.0, ticks * rate)
        for a in range(m):
            limited[n, a] = limited[n, a] + seg_delta[n, slot, a] * alpha
        g = min(1.0, max(0.0, gain[n] + slope * ticks))
        gain[n] = 0.0 if g < 1e-12 else (1.0 if g > 1.0 - 1e-12 else g)


@dataclass
class BatchResult:
    """Per-loop outcome of a batch (arrays of shape ``(N,)`` unless noted).

    ``trajectories`` holds ``p``, ``v``, ``x2d``, ``F``, ``F_ref`` at the control rate,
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
    trajectories: dict[str, FloatArray] = field(default_factory=dict)

    @property
    def bounded(self) -> np.ndarray:
        """Neither unbounded nor oscillating."""
        return ~(self.unbounded | self.oscillating)


def simulate_batch(law: Law, barriers: Sequence[Barrier], dt: float,
                   K: tuple[float, float], population: OperatorPopulation,
                   device: DeviceProfile, duration: float, *,
                   start_position: ArrayLike, start_velocity: ArrayLike | None = None,
                   window_s: float = 2.0, oscillation_tol: float = 0.1,
                   record: Sequence[int] = (), gains: bool = True,
                   channel: ChannelModel | None = None, faults: FaultPolicy | None = None,
                   loops: ArrayLike | None = None) -> BatchResult:
    """Fly ``N`` closed loops of one force law, one per operator of ``population``.

    Parameters
    ----------
    law : Law
        The force law (one generator steps every loop).
    barriers : sequence of Barrier
        Obstacles.
    dt : float
        Control period, s.
    K : tuple of float
        CBF gains.
    population : OperatorPopulation
        The operators (and their device force scales).
    device : DeviceProfile
        Device map, peak force, workspace, servo rate (``force_scale`` is the population's).
    duration : float
        Flight time, s.
    start_position : sequence of float
        Start of every loop, m.
    start_velocity : sequence of float, optional
        Start velocity (default rest), m/s.
    window_s : float
        Final window over which oscillation is measured, s.
    oscillation_tol : float
        RMS velocity deviation (m/s) above which a run is oscillating.
    record : sequence of int
        Loops whose control-rate trajectories are kept.
    gains : bool
        Compute each operator's ``γ_h`` and small-gain number (NaN otherwise).
    channel : ChannelModel, optional
        The network on the UAV state and command links (default: ideal).
    faults : FaultPolicy, optional
        Watchdog timeouts (default :class:`~safeteleop.loop.faults.FaultPolicy`).
    loops : array_like of int, optional
        Channel stream index of each loop (default ``0 … N−1``); loop ``i`` with
        stream ``s`` sees the packet fates of :func:`~safeteleop.loop.simulation.simulate`
        with ``loop=s``.

    Returns
    -------
    BatchResult
        Per-loop metrics.
    """
    N, m = population.size, population.dim
    servo = device.servo_period
    period_ticks = round(dt / servo)
    if period_ticks < 1 or abs(period_ticks * servo - dt) > 1e-9 * dt:
        raise ValueError(f"dt ({dt:g} s) must be a whole number of servo periods ({servo:g} s)")
    steps = round(duration / dt)
    generator = law.create(barriers, dt, K)
    k_v = law.storage_scale(dt)
    P = np.tile(np.asarray(start_position, dtype=float), (N, 1))
    V = np.zeros((N, m)) if start_velocity is None else np.tile(start_velocity, (N, 1)).astype(
        float)
    V0 = V.copy()
    # The operators' exact zero-order-hold discretisation, per loop.
    augmented = np.zeros((N, 3, 3))
    augmented[:, 0, 1] = 1.0
    augmented[:, 1, 0] = -population.stiffness_n_per_m / population.mass_kg
    augmented[:, 1, 1] = -population.damping_ns_per_m / population.mass_kg
    augmented[:, 1, 2] = 1.0 / population.mass_kg
    transition = expm_batch(augmented * servo)
    phi = np.ascontiguousarray(transition[:, :2, :2])
    gamma = np.ascontiguousarray(transition[:, :2, 2])
    delay = np.rint(population.reaction_delay_s / servo).astype(np.int64)
    H = int(delay.max()) // period_ticks + 2
    # The device output of each period (rate limit and ramp), a ring of H periods.
    seg_start = np.zeros((N, H, m))
    seg_delta = np.zeros((N, H, m))
    seg_rate = np.full((N, H), np.inf)
    seg_gain = np.zeros((N, H))
    seg_slope = np.zeros((N, H))
    limited = np.zeros((N, m))
    gain = np.zeros(N)
    target = np.zeros((N, m))
    held = np.zeros((N, m))
    plan = np.ascontiguousarray(population.plan_displacement_m)
    plan_step = float(population.plan_times[1] - population.plan_times[0])
    D = plan[:, 0, :].copy()
    Ddot = np.zeros((N, m))
    limit = device.workspace(m)
    record = list(record)
    traces: dict[str, list[FloatArray]] = {k: [] for k in ("p", "v", "x2d", "F", "F_ref")}
    policy = faults or FaultPolicy()
    network = _Network(channel, steps, dt, N, loops, policy) if channel is not None and \
        not channel.ideal else None
    fallback = np.asarray(start_position, dtype=float)

    force_energy = np.zeros(N)
    input_energy = np.zeros(N)
    error_energy = np.zeros(N)
    max_force = np.zeros(N)
    min_h = np.full(N, np.inf)
    unbounded = np.zeros(N, dtype=bool)
    paused_steps = np.zeros(N, dtype=np.int64)
    stale_state = np.zeros(N, dtype=np.int64)
    stale_command = np.zeros(N, dtype=np.int64)
    was_stale = np.zeros(N, dtype=bool)
    was_stale_command = np.zeros(N, dtype=bool)
    window = max(1, round(window_s / dt))
    v_sum = np.zeros((N, m))
    v_sq = np.zeros(N)
    speed_limit = 3.0 * float(np.max(device.max_speed(m)))
    x2d = np.empty((N, m))
    for i in range(steps):
        t = i * dt
        _command(D, device.velocity_gain, device.dead_zone_m, x2d)
        # The station's watchdogs (faults.FaultHandler, vectorised): the newest state held.
        if network is None:
            Pr, Vr, arrived = P, V, np.ones(N, dtype=bool)
            stale = np.zeros(N, dtype=bool)
        else:
            Pr, Vr, arrived, stale = network.state(i, t, P, V)
        usable = arrived & ~stale & np.isfinite(Pr).all(axis=1) & np.isfinite(Vr).all(axis=1)
        stale_state += stale & ~was_stale
        was_stale = stale
        paused = ~usable
        any_paused = bool(paused.any())
        if any_paused:  # the safe state for some loops: law paused (tank kept), command zero
            paused_steps += paused
            energy = generator.energy
            F = generator.step(np.where(paused[:, None], fallback, Pr),
                               np.where(paused[:, None], 0.0, Vr), x2d)
            generator.keep_energy(energy, paused)
            F = np.where(paused[:, None], 0.0, F)
            F_ref = np.where(paused[:, None], 0.0, generator.reference_force)
            sent = np.where(paused[:, None], 0.0, x2d)
        else:
            F = generator.step(Pr, Vr, x2d)
            F_ref = generator.reference_force
            sent = x2d
        if network is None:
            command = sent
        else:
            command, stale_now = network.command(i, t, sent)
            stale_command += stale_now & ~was_stale_command
            was_stale_command = stale_now
        u_ref = np.where(np.isfinite(V), (command - V) / dt, 0.0)
        _bookkeep(F, F_ref, sent, population.force_scale, device.peak_force_n, held, dt,
                  force_energy, input_energy, error_energy, max_force)
        # The device output of this period (device.force_segment, fused): writes the
        # segment into its slot and moves limited/gain/target to the period's end.
        _output_segments(held, paused, limited, gain, target, device.force_rate_n_per_s * servo,
                  servo / device.force_ramp_s, period_ticks, i % H, seg_start, seg_delta,
                  seg_rate, seg_gain, seg_slope)
        np.minimum(min_h, barrier_values(barriers, P).min(axis=1), out=min_h)
        if i >= steps - window:
            v_sum += V
            v_sq += np.sum(V * V, axis=1)
        if record:
            for name, value in (("p", P), ("v", V), ("x2d", sent), ("F", F), ("F_ref", F_ref)):
                traces[name].append(value[record].copy())
        _advance(i * period_ticks, period_ticks, servo, P, V, u_ref, D, Ddot, seg_start,
                 seg_delta, seg_rate, seg_gain, seg_slope, period_ticks, phi, gamma,
                 population.stiffness_n_per_m, population.reaction_gain_m_per_n, delay,
                 float(population.plan_times[0]), plan_step, plan, limit)
        speed_sq = np.einsum("ij,ij->i", V, V)
        unbounded |= ~(speed_sq <= speed_limit**2)  # also catches NaN
    k = law.k
    bound = input_energy / k**2 + 2.0 / k * (storage(V0, k_v) + law.E0)
    mean = v_sum / window
    oscillation = np.sqrt(np.maximum(v_sq / window - np.sum(mean * mean, axis=1), 0.0))
    gamma_h = population.l2_gain(device) if gains else np.full(N, np.nan)
    return BatchResult(
        force_energy=force_energy, input_energy=input_energy, bound=bound,
        margin=bound - force_energy, max_force=max_force, min_distance_m=min_h,
        collided=min_h < 0.0, rms_force_error=np.sqrt(error_energy / (steps * dt)),
        oscillation=oscillation, unbounded=unbounded,
        oscillating=oscillation > oscillation_tol, gamma_h=gamma_h,
        small_gain=(population.force_scale * gamma_h / k if law.guaranteed
                    else np.full(N, np.inf)),
        steps=steps, paused_fraction=paused_steps / steps, stale_state=stale_state,
        stale_command=stale_command,
        lost=(np.asarray(network.lost) if network is not None
              else np.zeros(N, dtype=np.int64)),
        trajectories={name: np.array(values) for name, values in traces.items()} if record
        else {})
