r"""Force laws of the paper's related work, under the same generator protocol.

All take the state and command of the loop and return a force in m/s² (the
package's force units), batch-first, so that the simulation loop and the batch
simulator fly them exactly like the paper's methods. Parameters are ours (the
papers tune them to their vehicles); they are documented on each class.

- :class:`RiskFieldGenerator` — parametric risk field (Lam et al., IEEE T-SMC-B
  2009): around each obstacle a risk zone whose depth grows with the stopping
  distance ``v_a²/(2 a_max)`` and a look-ahead ``v_a t_ahead`` (``v_a`` the
  approach speed), a critical radius ``r_c`` inside which the force is largest;
  the force pushes along ``∇h`` with magnitude ``F_max · clip(1 − (h − r_c)/(d_stop +
  d_ahead), 0, 1)``.
- :class:`TimeToCollisionGenerator` — Brandt & Colton (2010): magnitude growing as
  the time to collision ``τ = h / v_a`` shrinks, ``F_max · clip(1 − τ/τ_max, 0, 1)``.
- :class:`SaturationGenerator` — the CBF reference force saturated in norm,
  ``F_ref · min(1, F_max/‖F_ref‖)``: a static bound, no memory.
- :class:`NoForceGenerator` — no force at all; with shared autonomy, the plain CBF
  safety filter (the UAV kept safe, the person told nothing).
- :class:`PassivityTankGenerator` — the passivity projection with an energy tank
  (as the L2 method has one): ``x2dᵀF ≥ V̇ + k‖F‖² − E/Δt``, a ball of centre
  ``x2d/(2k)``, and ``E⁺ = min(E_max, E + Δt (x2dᵀF − V̇ − k‖F‖²))``; the fused kernel
  runs it like the paper's laws, with the generators' one tank.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from safeteleop.law import limits
from safeteleop.law.authority import (
    Authority,
    check_shared_gains,
    limit_command,
    reached_velocity,
)
from safeteleop.law.cbf.barriers import CENTRE_TOLERANCE, Barrier, as_barriers
from safeteleop.law.cbf.filter import DEFAULT_K
from safeteleop.law.cbf.reference_force import reference_force_unchecked
from safeteleop.law.generators import CBFGenerator, RawCBFGenerator
from safeteleop.law.kernels import compiled
from safeteleop.law.laws import (
    Law,
    NoForceLaw,
    PassivityTankLaw,
    RiskFieldLaw,
    SaturationLaw,
    TimeToCollisionLaw,
)
from safeteleop.law.projection.passivity import passivity_ball
from safeteleop.law.projection.storage import storage_rate
from safeteleop.law.protocol import LawGenerator
from safeteleop.validation import FloatArray


def _approach(
    barriers: Sequence[Barrier], p: FloatArray, v: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return ``h (N, nb)``, approach speed ``v_a = max(0, −∇hᵀv)`` and ``∇h (N, nb, m)``."""
    h = np.stack([np.asarray(b.value(p)) for b in barriers], axis=-1)
    gradient = np.stack([b.gradient(p) for b in barriers], axis=-2)
    speed = np.maximum(0.0, -np.einsum("nbm,nm->nb", gradient, v))
    return h, speed, gradient


class _FieldGenerator(LawGenerator, abc.ABC):
    """Shared state of the field-based laws (no reference force, no tank).

    With shared autonomy the UAV flies the CBF-filtered command (gains ``K``), which these
    laws do not otherwise compute: :attr:`command` runs the CBF filter for it.

    Parameters
    ----------
    barriers, dt
        The obstacles and the control period (s).
    law : Law, optional
        The law (default: the law of ``parameters``).
    K : pair of float
        CBF gains of the filter the UAV flies with shared autonomy.
    command_limit : float
        The fastest velocity command sent, m/s (as the CBF laws').
    **parameters : Any
        The law's parameters, when no ``law`` is given.
    """

    def __init__(
        self,
        barriers: Barrier | Sequence[Barrier],
        dt: float,
        law: Law | None = None,
        *,
        K: Sequence[float] = DEFAULT_K,
        command_limit: float | None = None,
        **parameters: Any,
    ) -> None:
        self.law = self._law_of(law, parameters)
        self.command_limit = limits.command_limit(command_limit)
        self.barriers = as_barriers(barriers)
        self.dt = limits.period(dt)
        self.K = limits.cbf_gains(K)
        self.authority = self.law.authority
        if self.authority is Authority.SHARED:
            check_shared_gains(self.K, self.dt)
        self.reset()

    def reset(self) -> None:
        """Forget the last step."""
        self._F: FloatArray = np.zeros(0)
        self._command: FloatArray = np.zeros(0)
        self._status: np.ndarray = np.zeros(0, dtype=np.int8)

    @property
    def energy(self) -> FloatArray:
        """No tank: zeros of the batch shape."""
        return np.zeros(self._F.shape[:-1])

    @property
    def reference_force(self) -> FloatArray:
        """The force itself (these laws have no separate reference)."""
        return self._F.copy()

    @property
    def command(self) -> FloatArray:
        """The command the UAV flies after the last step: ``x2d`` or the CBF-filtered one."""
        return self._command.copy()

    @property
    def status(self) -> np.ndarray:
        """Per-sample status of the last step (``compiled.STATUS_*``, as the CBF laws')."""
        return self._status.copy()

    @abc.abstractmethod
    def _magnitude(self, h: FloatArray, speed: FloatArray) -> FloatArray:
        """Force magnitude per obstacle ``(N, nb)`` from ``h`` and the approach speed."""

    def step(
        self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike, paused: ArrayLike | None = None
    ) -> FloatArray:
        """Return the force (m/s²) for this state; the command does not enter.

        As :meth:`HapticGenerator.step <safeteleop.law.protocol.HapticGenerator.step>`:
        ``p, v, x2d`` of shape ``(m,)`` or ``(N, m)``; paused loops get zero force.
        """
        position = np.atleast_2d(np.asarray(p, dtype=np.float64))
        velocity = np.atleast_2d(np.asarray(v, dtype=np.float64))
        flying = (
            np.ones(position.shape[0], dtype=bool)
            if paused is None
            else ~np.broadcast_to(np.asarray(paused, dtype=bool), np.shape(p)[:-1]).reshape(-1)
        )
        # As the CBF laws: a sample with a NaN, an infinity or an entry beyond MAX_INPUT
        # gets zero force (the station's watchdogs name the fault).
        command = np.atleast_2d(np.array(x2d, dtype=np.float64))
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(position).all(axis=1) & np.isfinite(velocity).all(axis=1)
            finite &= np.isfinite(command).all(axis=1)
            in_range = (
                (np.abs(position) <= compiled.MAX_INPUT).all(axis=1)
                & (np.abs(velocity) <= compiled.MAX_INPUT).all(axis=1)
                & (np.abs(command) <= compiled.MAX_INPUT).all(axis=1)
            )
        # At a round obstacle's centre the distance has no gradient: zero force and a
        # status, as the CBF laws give (not an error).
        centre = np.zeros(position.shape[0], dtype=bool)
        for barrier in self.barriers:
            if in_range.any() and hasattr(barrier, "radius"):
                gap = np.full(position.shape[0], np.inf)
                gap[in_range] = np.abs(
                    np.asarray(barrier.value(position[in_range])) + barrier.radius
                )
                centre |= gap <= CENTRE_TOLERANCE
        self._status = np.select(
            [~flying, ~finite, ~in_range, centre],
            [compiled.STATUS_PAUSED, compiled.STATUS_NONFINITE, compiled.STATUS_OUT_OF_RANGE,
             compiled.STATUS_CENTRE],
            compiled.STATUS_OK,
        ).astype(np.int8).reshape(np.shape(p)[:-1])  # fmt: skip
        flying &= in_range & ~centre
        F: FloatArray = np.zeros_like(position)
        if flying.any():
            h, speed, gradient = _approach(self.barriers, position[flying], velocity[flying])
            magnitude = np.where(np.isfinite(h) & np.isfinite(speed), self._magnitude(h, speed), 0)
            F[flying] = np.einsum("nb,nbm->nm", magnitude, gradient)
            if self.authority is Authority.SHARED:
                F_cbf = reference_force_unchecked(
                    position[flying],
                    velocity[flying],
                    command[flying],
                    self.barriers,
                    self.dt,
                    *self.K,
                    sampled=True,
                )
                command[flying] = limit_command(
                    reached_velocity(command[flying], F_cbf, self.dt, self.authority),
                    F_cbf,
                    self.command_limit,
                )
        command = limit_command(command, np.zeros_like(command), self.command_limit)
        self._F = F.reshape(np.shape(p))
        self._command = command.reshape(np.shape(p))
        return self._F.copy()


class RiskFieldGenerator(_FieldGenerator, law=RiskFieldLaw):
    """Parametric risk field (Lam et al. 2009), summed over obstacles.

    Parameters
    ----------
    barriers, dt, law, K
        As for every field law.
    **parameters : Any
        Of :class:`~safeteleop.law.laws.RiskFieldLaw`: ``max_force``,
        ``max_deceleration``, ``look_ahead_s``, ``critical_radius_m``, ``authority``.
    """

    def _magnitude(self, h: FloatArray, speed: FloatArray) -> FloatArray:
        depth = speed**2 / (2.0 * self.max_deceleration) + speed * self.look_ahead_s
        risk = 1.0 - (h - self.critical_radius_m) / np.maximum(depth, 1e-9)
        inside = h <= self.critical_radius_m
        return self.max_force * np.where(inside, 1.0, np.clip(risk, 0.0, 1.0))


class TimeToCollisionGenerator(_FieldGenerator, law=TimeToCollisionLaw):
    """Time-to-collision force (Brandt & Colton 2010), summed over obstacles.

    Parameters
    ----------
    barriers, dt, law, K
        As for every field law.
    **parameters : Any
        Of :class:`~safeteleop.law.laws.TimeToCollisionLaw`: ``max_force``,
        ``horizon_s``, ``authority``.
    """

    def _magnitude(self, h: FloatArray, speed: FloatArray) -> FloatArray:
        tau = np.maximum(h, 0.0) / np.maximum(speed, 1e-9)
        return self.max_force * np.clip(1.0 - tau / self.horizon_s, 0.0, 1.0) * (speed > 0)


class SaturationGenerator(RawCBFGenerator, law=SaturationLaw):
    """The CBF reference force saturated in norm at ``max_force`` (m/s²).

    Parameters
    ----------
    barriers, dt, law, K, backend
        As for the CBF generators.
    **parameters : Any
        Of :class:`~safeteleop.law.laws.SaturationLaw`: ``max_force``, ``authority``.
    """

    def step(
        self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike, paused: ArrayLike | None = None
    ) -> FloatArray:
        """Return the CBF force saturated in norm, m/s² (arguments as the CBF generators')."""
        F_ref = super().step(p, v, x2d, paused)
        norm = np.sqrt(np.sum(F_ref * F_ref, axis=-1, keepdims=True))
        return F_ref * np.minimum(1.0, self.max_force / np.maximum(norm, 1e-300))


class NoForceGenerator(RawCBFGenerator, law=NoForceLaw):
    """No force: ``F = 0`` always, ``F_ref`` the CBF's.

    With shared autonomy, the plain CBF safety filter many systems deploy: the UAV is kept
    safe, the person feels nothing.

    Parameters
    ----------
    barriers, dt, law, K, backend
        As for the CBF generators.
    **parameters : Any
        Of :class:`~safeteleop.law.laws.NoForceLaw` (``authority``).
    """

    def step(
        self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike, paused: ArrayLike | None = None
    ) -> FloatArray:
        """Return zero force, m/s² (the CBF step still runs: ``F_ref`` and the command)."""
        return np.zeros_like(super().step(p, v, x2d, paused))


class PassivityTankGenerator(CBFGenerator, law=PassivityTankLaw):
    """The passivity projection with an energy tank (the kernel's ``METHOD_PASSIVITY_TANK``).

    Parameters
    ----------
    barriers, dt, law, K, backend
        As for the CBF generators.
    **parameters : Any
        Of :class:`~safeteleop.law.laws.PassivityTankLaw`: ``k``, ``k_v``, ``E_max``,
        ``E0``, ``energy_rate``, ``authority``; ``k*k_v/dt`` within
        :func:`~safeteleop.law.limits.ratio_limit`.
    """

    _method_code = compiled.METHOD_PASSIVITY_TANK

    def _project_numpy(
        self, F_ref: FloatArray, x2d: FloatArray, v: FloatArray, E: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        reached = reached_velocity(x2d, F_ref, self.dt, self.authority)
        centre, radius_sq = passivity_ball(
            x2d, v, self.k, self.k_v, self.dt, self.energy_rate, reached
        )
        radius = np.sqrt(np.maximum(radius_sq + E / (self.k * self.dt), 0.0))
        offset = F_ref - centre
        distance = np.sqrt(np.sum(offset * offset, axis=-1))
        outside = distance > radius  # 1 inside, r/d outside (also when both are infinite)
        scale = np.where(outside, radius / np.where(outside, distance, 1.0), 1.0)
        F = centre + offset * scale[..., None]
        supply = (
            np.sum(x2d * F, axis=-1)
            - storage_rate(reached, v, self.k_v, self.dt, self.energy_rate)
            - self.k * np.sum(F * F, axis=-1)
        )
        return F, np.clip(E + self.dt * supply, 0.0, self.E_max)
