r"""The simulated operator: a passive hand plus a voluntary, delayed reaction (SPEC §3).

A person both yields to a force and reacts to it. The stylus position ``d`` (m)
is a mass-spring-damper pulled towards the intended displacement and pushed by
the device force ``f`` (N):

.. math::  M \ddot d + B \dot d + K_h (d - d_{int}(t)) = f ,

(defaults ``M = 0.554 kg``, ``B = 6.45 N·s/m``, ``K_h = 135 N/m``: van Beek et al.,
Sci. Rep. 2015, srep18004), and the intention is a plan plus the felt force,
scaled and delayed by a reaction time:

.. math::  d_{int}(t) = d_{plan}(t) + G_v\, f(t - \tau).

With ``G_v = 0`` the operator ignores the cue. The hand is integrated exactly
(zero-order hold on the force) at the device rate.

The operator's L2 gain from device force to commanded velocity is

.. math::

    \gamma_h = G \sup_\omega
    \frac{\lvert K_h G_v e^{-j\omega\tau} + 1 \rvert}{\lvert K_h - M\omega^2 + jB\omega \rvert},

where ``G`` is the device's velocity gain (the dead-zone and the workspace stops
are nonexpansive, so they do not add gain). The small-gain condition of the
paper is ``c_F γ_h / k < 1`` (:func:`small_gain_number`).

The hand's tick (:func:`hand_step`), the plan's smoothstep easing
(:func:`smoothstep_weights`) and ``γ_h`` (:func:`peak_gain`) are each one function,
compiled where the batch simulator's kernels call them, that this module's objects
call too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike
from scipy import interpolate

from safeteleop import validation
from safeteleop.loop.device import DeviceProfile, within
from safeteleop.loop.plants import settled
from safeteleop.validation import FloatArray

#: Frequencies at which :func:`peak_gain` searches, relative to the hand's natural
#: frequency ``√(K_h/M)``: zero, then 400 points from 10⁻³ to 10².
#: The hand's parameters, in the order the hand's kernels take them (mass, damping,
#: stiffness, reaction gain, reaction delay): an operator's and a population's fields.
HAND = (
    "mass_kg",
    "damping_ns_per_m",
    "stiffness_n_per_m",
    "reaction_gain_m_per_n",
    "reaction_delay_s",
)


def hand_of(operator: Any) -> tuple[Any, ...]:
    """Return the hand's parameters of ``operator`` (one model or a population), in order."""
    return tuple(getattr(operator, name) for name in HAND)


GAIN_GRID = np.concatenate([[0.0], np.geomspace(1e-3, 1e2, 400)])
_GOLDEN = 0.618033988749895


@njit(cache=True, error_model="numpy", inline="always")
def _response(w, mass, damping, stiffness, reaction, delay):  # pragma: no cover - compiled
    """``|K_h G_v e^{-jωτ} + 1| / |K_h − Mω² + jBω|`` at ``ω = w``, m/N."""
    re = stiffness * reaction * math.cos(w * delay) + 1.0
    im = -stiffness * reaction * math.sin(w * delay)
    den_re = stiffness - mass * w * w
    den_im = damping * w
    return math.sqrt((re * re + im * im) / (den_re * den_re + den_im * den_im))


@njit(cache=True, error_model="numpy")
def peak_gain(mass, damping, stiffness, reaction, delay, grid):  # pragma: no cover
    """``sup_ω |d/f|(jω)`` (m/N): the best of ``grid`` (× ``√(K_h/M)``), refined.

    The grid's best point is refined by 40 golden-section steps within ±4 % of it.
    """
    natural = math.sqrt(stiffness / mass)
    best_w = 0.0
    best = 0.0
    for i in range(grid.shape[0]):
        w = grid[i] * natural
        value = _response(w, mass, damping, stiffness, reaction, delay)
        if value > best:
            best = value
            best_w = w
    low = best_w * 0.96
    high = best_w * 1.04 + 1e-9
    for _ in range(40):
        a = high - _GOLDEN * (high - low)
        b = low + _GOLDEN * (high - low)
        value_a = _response(a, mass, damping, stiffness, reaction, delay)
        value_b = _response(b, mass, damping, stiffness, reaction, delay)
        if value_a > value_b:
            high = b
        else:
            low = a
        best = max(best, value_a, value_b)
    return best


@njit(cache=True, error_model="numpy", parallel=True)
def peak_gains(mass, damping, stiffness, reaction, delay, grid, out):  # pragma: no cover
    """:func:`peak_gain` of every operator of a population, in parallel, into ``out``."""
    for n in prange(mass.shape[0]):
        out[n] = peak_gain(mass[n], damping[n], stiffness[n], reaction[n], delay[n], grid)


def small_gain_number(force_scale: ArrayLike, gamma_h: ArrayLike, k: ArrayLike) -> FloatArray:
    """Return ``c_F γ_h / k``: the paper's small-gain condition holds when it is below 1.

    Parameters
    ----------
    force_scale : array_like
        ``c_F``, N per m/s² of rendered force.
    gamma_h : array_like
        The operator's L2 gain, (m/s)/N.
    k : array_like
        The projection's gain parameter (the force's L2 gain from ``x2d`` is ``1/k``).

    Returns
    -------
    numpy.ndarray
        The number (dimensionless).
    """
    return np.asarray(force_scale) * np.asarray(gamma_h) / np.asarray(k)


@njit(cache=True, error_model="numpy", inline="always")
def hand_step(
    d, d_dot, plan, delayed, felt, stiffness, reaction, f00, f01, f10, f11, g0, g1, limit
):  # pragma: no cover - compiled
    """One servo tick of one axis of the hand (exact ZOH), stopped at ``±limit``.

    The drive ``K_h (d_plan + G_v f(t − τ)) + f`` is held over the tick; ``[[f00, f01],
    [f10, f11]]`` and ``(g0, g1)`` are the tick's transition matrix and input vector.
    Returns the new ``(d, ḋ)``; at a workspace face the stylus stops (``ḋ = 0``).
    """
    drive = stiffness * (plan + reaction * delayed) + felt
    d_next = f00 * d + f01 * d_dot + g0 * drive
    rate = f10 * d + f11 * d_dot + g1 * drive
    # Selects, not branches, so that the batch kernel's loop over loops vectorises.
    stopped = (d_next > limit) | (d_next < -limit)
    return settled(within(d_next, limit)), 0.0 if stopped else settled(rate)


@njit(cache=True, error_model="numpy")
def hand_steps(
    d, d_dot, plan, delayed, felt, stiffness, reaction, phi, gamma, limit, d_out, d_dot_out
):  # pragma: no cover - compiled
    """:func:`hand_step` for every axis of one hand, into ``d_out`` and ``d_dot_out``."""
    for a in range(d.shape[0]):
        d_out[a], d_dot_out[a] = hand_step(
            d[a],
            d_dot[a],
            plan[a],
            delayed[a],
            felt[a],
            stiffness,
            reaction,
            phi[0, 0],
            phi[0, 1],
            phi[1, 0],
            phi[1, 1],
            gamma[0],
            gamma[1],
            limit[a],
        )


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
    # Each matrix is scaled by its own norm, so a matrix's exponential does not depend
    # on the others in the stack.
    norm = np.abs(A).sum(axis=-1).max(axis=-1) if A.size else np.zeros(A.shape[:-2])
    squarings = np.where(norm > 0.5, np.ceil(np.log2(np.maximum(norm, 0.5) / 0.5)), 0.0)
    scaled = A / (2.0**squarings)[:, None, None]
    identity = np.broadcast_to(np.eye(A.shape[-1]), A.shape)
    result = identity.copy()
    term = identity.copy()
    for order in range(1, 19):
        term = term @ scaled / order
        result = result + term
    for count in range(int(squarings.max(initial=0.0))):
        result = np.where((squarings > count)[:, None, None], result @ result, result)
    return result


def hand_transitions(
    mass_kg: ArrayLike, damping_ns_per_m: ArrayLike, stiffness_n_per_m: ArrayLike, period: float
) -> tuple[FloatArray, FloatArray]:
    """Return the exact zero-order-hold discretisation of hands over one tick.

    The state ``z = (d, ḋ)`` moves as ``z⁺ = Φ z + Γ u`` under the held input
    ``u = K_h d_int + f`` of ``M d̈ + B ḋ + K_h d = u``.

    Parameters
    ----------
    mass_kg, damping_ns_per_m, stiffness_n_per_m : array_like
        ``(N,)`` hand parameters.
    period : float
        Tick length, s.

    Returns
    -------
    tuple of numpy.ndarray
        ``Φ (N, 2, 2)`` and ``Γ (N, 2)``, contiguous.
    """
    mass = np.atleast_1d(np.asarray(mass_kg, dtype=float))
    augmented = np.zeros((mass.shape[0], 3, 3))
    augmented[:, 0, 1] = 1.0
    augmented[:, 1, 0] = -np.asarray(stiffness_n_per_m) / mass
    augmented[:, 1, 1] = -np.asarray(damping_ns_per_m) / mass
    augmented[:, 1, 2] = 1.0 / mass
    transition = expm_batch(augmented * period)
    return (np.ascontiguousarray(transition[:, :2, :2]), np.ascontiguousarray(transition[:, :2, 2]))


def smoothstep_weights(times: FloatArray, t: ArrayLike) -> tuple[np.ndarray, FloatArray]:
    """Return the segment of ``times`` that holds each ``t`` and its eased position ``3u² − 2u³``.

    Parameters
    ----------
    times : numpy.ndarray
        Increasing keyframe times ``(n,)``, s.
    t : array_like
        Times, s; held at the first and last keyframe outside them.

    Returns
    -------
    tuple of numpy.ndarray
        Segment indices (``0 … n−2``) and the easing in ``[0, 1]``, each shaped as ``t``.
    """
    t = np.clip(np.asarray(t, dtype=np.float64), times[0], times[-1])
    index = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
    u = (t - times[index]) / (times[index + 1] - times[index])
    return index, u * u * (3.0 - 2.0 * u)


@dataclass(frozen=True)
class OperatorModel:
    """Parameters of the simulated operator.

    Parameters
    ----------
    mass_kg : float
        Hand-stylus mass ``M``, kg.
    damping_ns_per_m : float
        Hand damping ``B``, N·s/m.
    stiffness_n_per_m : float
        Hand (arm) stiffness ``K_h``, N/m.
    reaction_gain_m_per_n : float
        ``G_v``: how far (m) the intention moves per newton felt. The default
        0.05 m/N makes a felt 0.5 N take 2.5 cm off the intended displacement
        (0.5 m/s of command at the paper's gain): the operator heeds the cue,
        while ``c_F γ_h / k`` stays below 1 for every condition of the paper.
    reaction_delay_s : float
        ``τ``, the voluntary reaction time, s.
    """

    mass_kg: float = validation.bounded(0.554, strict=True, maximum=100.0)
    damping_ns_per_m: float = validation.bounded(6.45, strict=True, maximum=1e5)
    stiffness_n_per_m: float = validation.bounded(135.0, strict=True, maximum=1e6)
    reaction_gain_m_per_n: float = validation.bounded(0.05, maximum=10.0)
    reaction_delay_s: float = validation.bounded(0.2, maximum=10.0)

    def __post_init__(self) -> None:
        validation.check_fields(self)

    def frequency_response(self, omega: ArrayLike) -> FloatArray:
        """Return ``|d/f|(jω)`` in m/N, from device force to stylus displacement.

        Parameters
        ----------
        omega : array_like
            Angular frequencies, rad/s.

        Returns
        -------
        numpy.ndarray
            Magnitudes.
        """
        w = np.asarray(omega, dtype=np.float64)
        M, B, K = self.mass_kg, self.damping_ns_per_m, self.stiffness_n_per_m
        numerator = K * self.reaction_gain_m_per_n * np.exp(-1j * w * self.reaction_delay_s) + 1
        return np.abs(numerator / (K - M * w**2 + 1j * B * w))

    def l2_gain(self, device: DeviceProfile) -> float:
        """Return ``γ_h``, the L2 gain from device force (N) to commanded velocity (m/s).

        Parameters
        ----------
        device : DeviceProfile
            Supplies the velocity gain ``G``.

        Returns
        -------
        float
            ``γ_h`` in (m/s)/N.
        """
        return device.velocity_gain * peak_gain(*hand_of(self), GAIN_GRID)  # type: ignore[call-arg]


@dataclass(frozen=True)
class IntentionPlan:
    """The operator's plan ``d_plan(t)``: keyframes joined by a shape-preserving cubic.

    Parameters
    ----------
    times : array_like
        Strictly increasing keyframe times, s.
    displacement_m : array_like
        ``(n, m)`` intended stylus displacement at each keyframe, m.
    interpolation : {"pchip", "smoothstep"}
        ``pchip``: shape-preserving cubic (C¹); ``smoothstep``: each segment eased with
        ``3u² − 2u³`` (C¹, zero velocity at every keyframe), the form the batch
        simulator evaluates in its compiled kernel.
    """

    times: FloatArray
    displacement_m: FloatArray
    interpolation: str

    def __init__(
        self, times: ArrayLike, displacement_m: ArrayLike, interpolation: str = "pchip"
    ) -> None:
        t = validation.vectors("times", times)
        d = validation.vectors("displacement_m", displacement_m)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"times must be a list of at least 2 times, got shape {t.shape}")
        if np.any(np.diff(t) <= 0):
            raise ValueError("times must be strictly increasing")
        if d.ndim != 2 or d.shape[0] != t.size:
            raise ValueError(
                f"displacement_m must have one row per time ({t.size}), got shape {d.shape}"
            )
        if interpolation not in ("pchip", "smoothstep"):
            raise ValueError(
                f"interpolation must be 'pchip' or 'smoothstep', got {interpolation!r}"
            )
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "displacement_m", d)
        object.__setattr__(self, "interpolation", interpolation)
        # PCHIP: C¹, no overshoot between keyframes (a person does not wobble past a hold).
        object.__setattr__(self, "_curve", interpolate.PchipInterpolator(t, d, axis=0))

    @classmethod
    def from_velocity(
        cls, times: ArrayLike, velocity: ArrayLike, device: DeviceProfile
    ) -> IntentionPlan:
        """Build the plan from intended commanded velocities (m/s), via the device map.

        Parameters
        ----------
        times : array_like
            Keyframe times, s.
        velocity : array_like
            ``(n, m)`` intended commanded velocity at each keyframe, m/s.
        device : DeviceProfile
            Maps velocity back to displacement (inverse gain and dead-zone).

        Returns
        -------
        IntentionPlan
            The plan.
        """
        return cls(times, device.displacement_for(validation.vectors("velocity", velocity)))

    @property
    def dim(self) -> int:
        """Displacement dimension m."""
        return int(self.displacement_m.shape[1])

    def __call__(self, t: ArrayLike) -> FloatArray:
        """Return ``d_plan(t)`` (held constant outside the keyframes).

        Parameters
        ----------
        t : array_like
            Time(s), s.

        Returns
        -------
        numpy.ndarray
            Displacement ``(..., m)``, m.
        """
        clipped = np.clip(t, self.times[0], self.times[-1])
        if self.interpolation == "smoothstep":
            return smoothstep_plan(clipped, self.times, self.displacement_m)
        return np.asarray(self._curve(clipped))  # type: ignore[attr-defined]


def smoothstep_plan(t: ArrayLike, times: FloatArray, keyframes: FloatArray) -> FloatArray:
    """Evaluate keyframes ``(n, m)`` at ``t`` with smoothstep-eased segments.

    Parameters
    ----------
    t : array_like
        Times inside ``[times[0], times[-1]]``, s.
    times : numpy.ndarray
        Keyframe times ``(n,)``.
    keyframes : numpy.ndarray
        ``(n, m)`` displacements.

    Returns
    -------
    numpy.ndarray
        ``(..., m)`` displacements.
    """
    index, ease = smoothstep_weights(times, t)
    start = keyframes[index]
    return start + (keyframes[index + 1] - start) * ease[..., None]


@dataclass(frozen=True)
class Nudge:
    """A finite-energy push on the stylus: a half-sine force added to what the hand feels.

    The stability probe's excitation (:func:`~safeteleop.loop.batch.probe.stability_probe`):
    it enters the loop where the device force does, so the hand feels it and reacts to it
    as to the cue, and the loop's response to it is what the small-gain condition bounds.

    Parameters
    ----------
    start_s : float
        Onset, s (>= 0).
    duration_s : float
        Length, s, > 0.
    force_n : tuple of float
        Peak force ``(m,)``, N.
    """

    start_s: float
    duration_s: float
    force_n: tuple[float, ...]

    def __post_init__(self) -> None:
        validation.number("start_s", self.start_s, 0.0, maximum=1e6)
        validation.number("duration_s", self.duration_s, 0.0, strict=True, maximum=1e6)
        validation.vectors("force_n", self.force_n)

    @property
    def energy(self) -> float:
        """``∫‖w‖² dt = ‖force‖² duration / 2``, N² s."""
        return float(np.sum(np.square(self.force_n))) * self.duration_s / 2.0

    def ticks(self, period: float) -> FloatArray:
        """Return the force at every servo tick ``k · period`` until it ends, then a zero row.

        Both loops read these samples (the batch's kernel and
        :class:`SimulatedOperator`), so they feel the same numbers.
        """
        count = int(np.ceil((self.start_s + self.duration_s) / period)) + 1
        phase = (np.arange(count) * period - self.start_s) / self.duration_s
        inside = (phase >= 0.0) & (phase <= 1.0)
        shape = np.where(inside, np.sin(np.pi * np.clip(phase, 0.0, 1.0)), 0.0)
        samples = shape[:, None] * np.asarray(self.force_n, dtype=np.float64)
        return np.vstack([samples, np.zeros((1, samples.shape[1]))])


class SimulatedOperator:
    """The operator as a device-rate dynamical system: force in, stylus displacement out.

    Parameters
    ----------
    model : OperatorModel
        Hand and reaction parameters.
    plan : IntentionPlan
        The intention ``d_plan(t)``.
    device : DeviceProfile
        The device (servo period, workspace).
    nudge : Nudge, optional
        A push on the stylus, felt with the device's force.
    """

    def __init__(
        self,
        model: OperatorModel,
        plan: IntentionPlan,
        device: DeviceProfile,
        nudge: Nudge | None = None,
    ) -> None:
        self.model = model
        self.plan = plan
        self.device = device
        self.nudge = nudge
        self.dim = plan.dim
        self.period = device.servo_period
        self._limit = device.workspace(self.dim)
        phi, gamma = hand_transitions(
            model.mass_kg, model.damping_ns_per_m, model.stiffness_n_per_m, self.period
        )
        self._phi, self._gamma = phi[0], gamma[0]
        self._delay_ticks = round(model.reaction_delay_s / self.period)
        # The plan sampled once at the device rate (held after its last keyframe).
        ticks = np.arange(int(np.ceil(plan.times[-1] / self.period)) + 2) * self.period
        self._plan_ticks = plan(ticks)
        if nudge is not None and len(nudge.force_n) != self.dim:
            raise ValueError(
                f"nudge.force_n must have {self.dim} entries, got {len(nudge.force_n)}"
            )
        self._nudge_ticks = nudge.ticks(self.period) if nudge is not None else None
        self.reset()

    def reset(self) -> None:
        """Start at rest on the plan's first displacement, with no felt force."""
        self.t = 0.0
        self._tick = 0
        self.d = self._plan_ticks[0].copy()
        self.d_dot = np.zeros(self.dim)
        self._felt = np.zeros((self._delay_ticks + 1, self.dim))
        self._head = 0

    def step(self, force_n: FloatArray) -> FloatArray:
        """Feel ``force_n`` (N) for one servo period and return the new displacement (m).

        Parameters
        ----------
        force_n : numpy.ndarray
            ``(m,)`` device force during this period, N.

        Returns
        -------
        numpy.ndarray
            Stylus displacement after the period, m.
        """
        if self._nudge_ticks is not None:  # pushed: felt with the device's force
            force_n = force_n + self._nudge_ticks[min(self._tick, self._nudge_ticks.shape[0] - 1)]
        self._felt[self._head] = force_n
        delayed = self._felt[(self._head + 1) % self._felt.shape[0]]
        self._head = (self._head + 1) % self._felt.shape[0]
        plan = self._plan_ticks[min(self._tick, self._plan_ticks.shape[0] - 1)]
        d, d_dot = np.empty(self.dim), np.empty(self.dim)
        hand_steps(
            self.d,
            self.d_dot,
            plan,
            delayed,
            np.asarray(force_n, dtype=float),
            self.model.stiffness_n_per_m,
            self.model.reaction_gain_m_per_n,
            self._phi,
            self._gamma,
            self._limit,
            d,
            d_dot,
        )
        self.d, self.d_dot = d, d_dot
        self._tick += 1
        self.t = self._tick * self.period
        return self.d
