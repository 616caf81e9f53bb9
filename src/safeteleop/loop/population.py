"""Populations of simulated operators: hands, reactions, force scales and intentions.

:class:`OperatorPopulation` holds ``N`` operators as arrays, each one an
:class:`~safeteleop.loop.operator.OperatorModel` and a smoothstep
:class:`~safeteleop.loop.operator.IntentionPlan` (:meth:`OperatorPopulation.model`,
:meth:`OperatorPopulation.plan`), so a loop of the batch simulator and the single loop
of the same operator fly the same person. :func:`sample_population` draws them: hand
parameters uniform in ranges, and an intention from one of :data:`PROFILES` —
random approaches to and retreats from the obstacle, or one approach followed by a
steady push against it — every plan ending with at least 3 s of constant command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.operator import (
    GAIN_GRID,
    HAND,
    IntentionPlan,
    OperatorModel,
    hand_of,
    peak_gains,
)
from safeteleop.validation import FloatArray

PROFILES = ("approach_retreat", "held_push")


#: The fields that vary from one operator of a population to the next: the hand's and the
#: device's force scale ``c_F``.
OPERATOR_FIELDS = (*HAND, "force_scale")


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
        for name in OPERATOR_FIELDS:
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
                f" got {self.plan_displacement_m.shape}"
            )
        if self.plan_times.size < 2 or np.any(np.diff(self.plan_times) <= 0):
            raise ValueError("plan_times must be at least 2 increasing times")

    @property
    def size(self) -> int:
        """Number of operators ``N``."""
        return int(self.mass_kg.shape[0])

    @property
    def dim(self) -> int:
        """Displacement dimension ``m``."""
        return int(self.plan_displacement_m.shape[2])

    def model(self, i: int) -> OperatorModel:
        """Return operator ``i`` as a single :class:`OperatorModel`."""
        return OperatorModel(
            float(self.mass_kg[i]),
            float(self.damping_ns_per_m[i]),
            float(self.stiffness_n_per_m[i]),
            float(self.reaction_gain_m_per_n[i]),
            float(self.reaction_delay_s[i]),
        )

    def plan(self, i: int) -> IntentionPlan:
        """Return operator ``i``'s intention as a smoothstep :class:`IntentionPlan`."""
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
            self.mass_kg[index],
            self.damping_ns_per_m[index],
            self.stiffness_n_per_m[index],
            self.reaction_gain_m_per_n[index],
            self.reaction_delay_s[index],
            self.force_scale[index],
            self.plan_times,
            self.plan_displacement_m[index],
            self.profile,
        )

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
        peaks = np.empty(self.size)
        peak_gains(*hand_of(self), GAIN_GRID, peaks)  # type: ignore[call-arg]
        return device.velocity_gain * peaks


def _segments(
    rng: np.random.Generator, duration: float, grid: float, profile: str, max_speed: float
) -> np.ndarray:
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


def sample_population(
    n: int,
    seed: int,
    *,
    device: DeviceProfile,
    duration: float,
    direction: ArrayLike = (0.0, 1.0),
    profile: str = "approach_retreat",
    mass_kg: tuple[float, float] = (0.3, 1.0),
    damping_ns_per_m: tuple[float, float] = (3.0, 12.0),
    stiffness_n_per_m: tuple[float, float] = (50.0, 400.0),
    reaction_gain_m_per_n: tuple[float, float] = (0.0, 0.15),
    reaction_delay_s: tuple[float, float] = (0.1, 0.3),
    force_scale: tuple[float, float] = (0.1, 0.6),
    plan_step_s: float = 0.5,
) -> OperatorPopulation:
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
    speeds = np.stack([_segments(rng, duration, plan_step_s, profile, max_speed) for _ in range(n)])
    velocity = speeds[..., None] * unit
    displacement = device.displacement_for(velocity)

    def draw(bounds: tuple[float, float]) -> FloatArray:
        return rng.uniform(bounds[0], bounds[1], n)

    return OperatorPopulation(
        draw(mass_kg),
        draw(damping_ns_per_m),
        draw(stiffness_n_per_m),
        draw(reaction_gain_m_per_n),
        draw(reaction_delay_s),
        draw(force_scale),
        times.astype(np.float64),
        np.asarray(displacement, dtype=np.float64),
        profile,
    )
