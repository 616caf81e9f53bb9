r"""Plants: what the reference acceleration ``u_ref`` drives, and what disturbs them.

:class:`DoubleIntegrator` is the paper's model (eq. double integrator),
``ṗ = v, v̇ = u + w`` with a disturbance acceleration ``w``, integrated exactly
under a zero-order hold. Other plants (the MuJoCo quadrotor,
:mod:`safeteleop.loop.quadrotor`) plug into the loops through the :class:`Plant`
protocol; :func:`make_plant` builds either by name. A :class:`Gust` is a disturbance
``w(t)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.cbf.barriers import Barrier
from safeteleop.loop import PLANTS
from safeteleop.validation import FloatArray

#: A velocity or hand state below this (m/s, m) is the round-off residue of one that
#: converges to zero, and is set to zero: left alone it decays geometrically into
#: subnormal numbers, whose arithmetic is 5x slower on x86 (measured in the batch
#: simulator), at a size with no physical meaning.
NEGLIGIBLE = 1e-150


@njit(cache=True, error_model="numpy", inline="always")
def settled(x):  # pragma: no cover - compiled
    """``x``, or 0 where ``|x| <`` :data:`NEGLIGIBLE` (NaN stays NaN); scalars or arrays."""
    return x * (np.abs(x) >= NEGLIGIBLE)


@njit(cache=True, error_model="numpy", inline="always")
def integrate(p, v, a, dt):  # pragma: no cover - compiled
    """Advance the double integrator ``dt`` under a held acceleration ``a``, exactly.

    ``(p + v dt + a dt²/2, v + a dt)``, for scalars or arrays alike (the batch
    simulator's kernels call it per axis, :class:`DoubleIntegrator` per vector); the new
    velocity is :func:`settled`.
    """
    return p + v * dt + 0.5 * a * dt * dt, settled(v + a * dt)


@runtime_checkable
class Plant(Protocol):
    """A UAV model the simulation loop can drive with commanded accelerations."""

    @property
    def position(self) -> FloatArray:
        """Position ``(m,)``, m."""
        ...

    @property
    def velocity(self) -> FloatArray:
        """Velocity ``(m,)``, m/s."""
        ...

    def reset(self, position: ArrayLike, velocity: ArrayLike) -> None:
        """Place the UAV."""
        ...

    def step(self, u: FloatArray, dt: float, disturbance: FloatArray | None = None) -> None:
        """Advance ``dt`` seconds under commanded acceleration ``u`` (held)."""
        ...


class DoubleIntegrator:
    """The paper's double integrator, integrated exactly (zero-order hold on ``u + w``).

    Parameters
    ----------
    dim : int
        Position dimension m (2 or 3).
    """

    def __init__(self, dim: int) -> None:
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self.dim = dim
        self._p = np.zeros(dim)
        self._v = np.zeros(dim)

    @property
    def position(self) -> FloatArray:
        """Position ``(m,)``, m."""
        return self._p

    @property
    def velocity(self) -> FloatArray:
        """Velocity ``(m,)``, m/s."""
        return self._v

    def reset(self, position: ArrayLike, velocity: ArrayLike) -> None:
        """Place the UAV at ``position`` (m) with ``velocity`` (m/s).

        Parameters
        ----------
        position : array_like
            ``(m,)`` start position.
        velocity : array_like
            ``(m,)`` start velocity.
        """
        self._p = validation.vectors("position", position, self.dim).copy()
        self._v = validation.vectors("velocity", velocity, self.dim).copy()

    def step(self, u: FloatArray, dt: float, disturbance: FloatArray | None = None) -> None:
        """Advance ``dt`` seconds: ``p += v dt + a dt²/2``, ``v += a dt`` with ``a = u + w``.

        Parameters
        ----------
        u : numpy.ndarray
            Commanded acceleration ``(m,)``, m/s².
        dt : float
            Step, s.
        disturbance : numpy.ndarray, optional
            Disturbance acceleration ``(m,)``, m/s².
        """
        a = u if disturbance is None else u + disturbance
        self._p, self._v = integrate(self._p, self._v, np.asarray(a, dtype=float), float(dt))


def airframe_radius(kind: str) -> float:
    """Return the airframe's radius of plant ``kind`` around its centre, m.

    0 for the double integrator (the paper's point model); for the MuJoCo quadrotor its
    rotor tips (:attr:`~safeteleop.loop.quadrotor.QuadrotorParams.airframe_radius_m`).
    """
    if kind == "point":
        return 0.0
    if kind == "mujoco":
        from safeteleop.loop.quadrotor import QuadrotorParams

        return QuadrotorParams().airframe_radius_m
    raise ValueError(f"plant must be one of {list(PLANTS)}, got {kind!r}")


def make_plant(kind: str, barriers: Sequence[Barrier], start_position: ArrayLike) -> Plant:
    """Return a fresh plant of ``kind``: ``point`` (double integrator) or ``mujoco``.

    Parameters
    ----------
    kind : str
        ``"point"`` or ``"mujoco"``.
    barriers : sequence of Barrier
        The obstacles (the MuJoCo model builds them).
    start_position : array_like
        ``(m,)`` start, m (its size is the dimension).

    Returns
    -------
    Plant
        The plant.
    """
    start = validation.vectors("start_position", start_position)
    if kind == "point":
        return DoubleIntegrator(start.shape[0])
    if kind == "mujoco":
        from safeteleop.loop.quadrotor import MujocoQuadrotor

        return MujocoQuadrotor(barriers, start.shape[0], start)
    raise ValueError(f"plant must be one of {list(PLANTS)}, got {kind!r}")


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
