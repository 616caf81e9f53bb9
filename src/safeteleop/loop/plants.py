r"""Plants: what the reference acceleration ``u_ref`` drives.

:class:`DoubleIntegrator` is the paper's model (eq. double integrator),
``ṗ = v, v̇ = u + w`` with a disturbance acceleration ``w``, integrated exactly
under a zero-order hold. Other plants (a MuJoCo quadrotor) plug into
:func:`safeteleop.loop.simulation.simulate` through the :class:`Plant` protocol.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.validation import FloatArray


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
        self._p = self._p + self._v * dt + 0.5 * a * dt * dt
        self._v = self._v + a * dt
