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

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law import compiled
from safeteleop.law.authority import Authority, reached_velocity
from safeteleop.law.barriers import Barrier, as_barriers
from safeteleop.law.cbf_filter import DEFAULT_K
from safeteleop.law.generators import Backend, CBFGenerator, Method, RawCBFGenerator
from safeteleop.law.passivity import passivity_ball, passivity_ratio_limit
from safeteleop.law.reference_force import reference_force_unchecked
from safeteleop.law.storage import EnergyRate, storage_rate
from safeteleop.validation import FloatArray


def _approach(barriers: Sequence[Barrier], p: FloatArray,
              v: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return ``h (N, nb)``, approach speed ``v_a = max(0, −∇hᵀv)`` and ``∇h (N, nb, m)``."""
    h = np.stack([np.asarray(b.value(p)) for b in barriers], axis=-1)
    gradient = np.stack([b.gradient(p) for b in barriers], axis=-2)
    speed = np.maximum(0.0, -np.einsum("nbm,nm->nb", gradient, v))
    return h, speed, gradient


class _FieldGenerator(abc.ABC):
    """Shared state of the field-based laws (no reference force, no tank).

    With shared autonomy the UAV flies the CBF-filtered command (gains ``K``), which these
    laws do not otherwise compute: :attr:`command` runs the CBF filter for it.
    """

    method: Method

    def __init__(self, barriers: Barrier | Sequence[Barrier], dt: float, *,
                 K: Sequence[float] = DEFAULT_K,
                 authority: Authority | str = Authority.OPERATOR) -> None:
        self.barriers = as_barriers(barriers)
        self.dt = validation.positive("dt", dt)
        self.K = validation.gains(K)
        self.authority = Authority.parse(authority)
        self.reset()

    def reset(self) -> None:
        """Forget the last step."""
        self._F: FloatArray = np.zeros(0)
        self._command: FloatArray = np.zeros(0)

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

    @abc.abstractmethod
    def _magnitude(self, h: FloatArray, speed: FloatArray) -> FloatArray:
        """Force magnitude per obstacle ``(N, nb)`` from ``h`` and the approach speed."""

    def step(self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike,
             paused: ArrayLike | None = None) -> FloatArray:
        """Return the force (m/s²) for this state; the command does not enter.

        As :meth:`HapticGenerator.step <safeteleop.law.generators.HapticGenerator.step>`:
        ``p, v, x2d`` of shape ``(m,)`` or ``(N, m)``; paused loops get zero force.
        """
        position = np.atleast_2d(np.asarray(p, dtype=np.float64))
        velocity = np.atleast_2d(np.asarray(v, dtype=np.float64))
        flying = np.ones(position.shape[0], dtype=bool) if paused is None else ~np.broadcast_to(
            np.asarray(paused, dtype=bool), np.shape(p)[:-1]).reshape(-1)
        # As the CBF laws: a sample with a NaN, an infinity or an entry beyond MAX_INPUT
        # gets zero force (the station's watchdogs name the fault).
        with np.errstate(invalid="ignore"):
            in_range = ((np.abs(position) <= compiled.MAX_INPUT).all(axis=1)
                        & (np.abs(velocity) <= compiled.MAX_INPUT).all(axis=1))
        flying &= in_range
        F: FloatArray = np.zeros_like(position)
        command = np.atleast_2d(np.array(x2d, dtype=np.float64))
        if flying.any():
            h, speed, gradient = _approach(self.barriers, position[flying], velocity[flying])
            magnitude = np.where(np.isfinite(h) & np.isfinite(speed),
                                 self._magnitude(h, speed), 0)
            F[flying] = np.einsum("nb,nbm->nm", magnitude, gradient)
            if self.authority is Authority.SHARED:
                F_cbf = reference_force_unchecked(position[flying], velocity[flying],
                                                  command[flying], self.barriers, self.dt,
                                                  *self.K)
                command[flying] = reached_velocity(command[flying], F_cbf, self.dt,
                                                   self.authority)
        self._F = F.reshape(np.shape(p))
        self._command = command.reshape(np.shape(p))
        return self._F.copy()


class RiskFieldGenerator(_FieldGenerator):
    """Parametric risk field (Lam et al. 2009), summed over obstacles.

    Parameters
    ----------
    barriers, dt
        The obstacles and the control period (s).
    max_force : float
        ``F_max``, m/s² (default 5).
    max_deceleration : float
        ``a_max`` of the stopping distance, m/s² (default 3).
    look_ahead_s : float
        ``t_ahead``, s (default 1).
    critical_radius_m : float
        ``r_c``, m (default 0.5).
    K : pair of float
        CBF gains of the filter the UAV flies with shared autonomy.
    authority : {"operator", "shared"}
        Who flies the UAV: with ``"shared"`` the CBF-filtered command (:attr:`command`).
    """

    method = Method.RISK_FIELD

    def __init__(self, barriers: Barrier | Sequence[Barrier], dt: float, *,
                 max_force: float = 5.0, max_deceleration: float = 3.0,
                 look_ahead_s: float = 1.0, critical_radius_m: float = 0.5,
                 K: Sequence[float] = DEFAULT_K,
                 authority: Authority | str = Authority.OPERATOR) -> None:
        self.max_force = validation.positive("max_force", max_force)
        self.max_deceleration = validation.positive("max_deceleration", max_deceleration)
        self.look_ahead_s = validation.nonnegative("look_ahead_s", look_ahead_s)
        self.critical_radius_m = validation.nonnegative("critical_radius_m", critical_radius_m)
        super().__init__(barriers, dt, K=K, authority=authority)

    def _magnitude(self, h: FloatArray, speed: FloatArray) -> FloatArray:
        depth = speed**2 / (2.0 * self.max_deceleration) + speed * self.look_ahead_s
        risk = 1.0 - (h - self.critical_radius_m) / np.maximum(depth, 1e-9)
        inside = h <= self.critical_radius_m
        return self.max_force * np.where(inside, 1.0, np.clip(risk, 0.0, 1.0))


class TimeToCollisionGenerator(_FieldGenerator):
    """Time-to-collision force (Brandt & Colton 2010), summed over obstacles.

    Parameters
    ----------
    barriers, dt
        The obstacles and the control period (s).
    max_force : float
        ``F_max``, m/s² (default 5).
    horizon_s : float
        ``τ_max``: no force for a longer time to collision, s (default 3).
    K, authority
        As for :class:`RiskFieldGenerator`.
    """

    method = Method.TIME_TO_COLLISION

    def __init__(self, barriers: Barrier | Sequence[Barrier], dt: float, *,
                 max_force: float = 5.0, horizon_s: float = 3.0,
                 K: Sequence[float] = DEFAULT_K,
                 authority: Authority | str = Authority.OPERATOR) -> None:
        self.max_force = validation.positive("max_force", max_force)
        self.horizon_s = validation.positive("horizon_s", horizon_s)
        super().__init__(barriers, dt, K=K, authority=authority)

    def _magnitude(self, h: FloatArray, speed: FloatArray) -> FloatArray:
        tau = np.maximum(h, 0.0) / np.maximum(speed, 1e-9)
        return self.max_force * np.clip(1.0 - tau / self.horizon_s, 0.0, 1.0) * (speed > 0)


class SaturationGenerator(RawCBFGenerator):
    """The CBF reference force saturated in norm at ``max_force`` (m/s², default 2).

    Parameters
    ----------
    barriers, dt
        The obstacles and the control period (s).
    max_force : float
        Saturation level, m/s².
    K, backend, authority
        As for the CBF generators.
    """

    method = Method.SATURATION

    def __init__(self, barriers: Barrier | Sequence[Barrier], dt: float, *,
                 max_force: float = 2.0, K: Sequence[float] = DEFAULT_K,
                 backend: Backend | str = Backend.NUMBA,
                 authority: Authority | str = Authority.OPERATOR) -> None:
        self.max_force = validation.positive("max_force", max_force)
        super().__init__(barriers, dt, K=K, backend=backend, authority=authority)

    def step(self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike,
             paused: ArrayLike | None = None) -> FloatArray:
        """Return the CBF force saturated in norm, m/s² (arguments as the CBF generators')."""
        F_ref = super().step(p, v, x2d, paused)
        norm = np.sqrt(np.sum(F_ref * F_ref, axis=-1, keepdims=True))
        return F_ref * np.minimum(1.0, self.max_force / np.maximum(norm, 1e-300))


class NoForceGenerator(RawCBFGenerator):
    """No force: ``F = 0`` always, ``F_ref`` the CBF's.

    With shared autonomy, the plain CBF safety filter many systems deploy: the UAV is kept
    safe, the person feels nothing.

    Parameters
    ----------
    barriers, dt
        The obstacles and the control period (s).
    K, backend, authority
        As for the CBF generators.
    """

    method = Method.NONE

    def step(self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike,
             paused: ArrayLike | None = None) -> FloatArray:
        """Return zero force, m/s² (the CBF step still runs: ``F_ref`` and the command)."""
        return np.zeros_like(super().step(p, v, x2d, paused))


class PassivityTankGenerator(CBFGenerator):
    """The passivity projection with an energy tank (the kernel's ``METHOD_PASSIVITY_TANK``).

    Parameters
    ----------
    barriers, dt
        The obstacles and the control period (s).
    k : float
        Passivity gain, > 0.
    k_v : float, optional
        Storage scale (default ``dt/(2k)``); ``k*k_v/dt`` must be in ``[0, 1]``
        (``[0, 1/2]`` with the sampled rate).
    E_max, E0 : float
        Tank capacity and initial energy.
    energy_rate : {"paper", "sampled"}
        The storage rate the supply and the tank cover (as for the passivity projection).
    K : pair of float
        CBF gains.
    backend : {"numba", "numpy"}
        Compiled kernel or pure NumPy (same results).
    authority : {"operator", "shared"}
        Who flies the UAV; with shared autonomy the storage rate is taken along the
        CBF-filtered loop (the energy the filter injects is not accounted: the tank stays
        at or above 0, unlike the L2 law's debt).
    """

    method = Method.PASSIVITY_TANK
    _method_code = compiled.METHOD_PASSIVITY_TANK

    def __init__(self, barriers: Barrier | Sequence[Barrier], dt: float, *, k: float = 1.0,
                 k_v: float | None = None, E_max: float = 0.05, E0: float = 0.0,
                 energy_rate: EnergyRate | str = EnergyRate.PAPER,
                 K: Sequence[float] = DEFAULT_K, backend: Backend | str = Backend.NUMBA,
                 authority: Authority | str = Authority.OPERATOR) -> None:
        super().__init__(barriers, dt, K=K, k=k, k_v=k_v, E_max=E_max, E0=E0,
                         energy_rate=energy_rate, backend=backend, authority=authority)

    def _check_ratio(self) -> None:
        validation.storage_ratio(
            self.k, self.k_v, self.dt, passivity_ratio_limit(self.energy_rate),
            f"the passivity projection with energy_rate={self.energy_rate.value!r}")

    def _project_numpy(self, F_ref: FloatArray, x2d: FloatArray, v: FloatArray,
                       E: FloatArray) -> tuple[FloatArray, FloatArray]:
        reached = reached_velocity(x2d, F_ref, self.dt, self.authority)
        centre, radius_sq = passivity_ball(x2d, v, self.k, self.k_v, self.dt,
                                           self.energy_rate, reached)
        radius = np.sqrt(np.maximum(radius_sq + E / (self.k * self.dt), 0.0))
        offset = F_ref - centre
        distance = np.sqrt(np.sum(offset * offset, axis=-1))
        outside = distance > radius  # 1 inside, r/d outside (also when both are infinite)
        scale = np.where(outside, radius / np.where(outside, distance, 1.0), 1.0)
        F = centre + offset * scale[..., None]
        supply = (np.sum(x2d * F, axis=-1)
                  - storage_rate(reached, v, self.k_v, self.dt, self.energy_rate)
                  - self.k * np.sum(F * F, axis=-1))
        return F, np.clip(E + self.dt * supply, 0.0, self.E_max)
