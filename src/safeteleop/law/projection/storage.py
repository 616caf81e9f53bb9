r"""The storage function ``V = (k_v/2)‖v‖²`` and its rate (paper eq. storage function).

Along the closed loop with the reference controller ``u_ref = (x2d − v)/dt``
the continuous-time rate is

.. math::  \dot V = \frac{k_v}{\Delta t} v^T (x_{2d} - v)   \qquad \text{(paper)}

while the exact one-step change of the sampled (deadbeat) loop is
``ΔV = (k_v/2)(‖x2d‖² − ‖v‖²)``, larger than ``V̇·dt`` by
``(k_v/2)‖x2d − v‖²``; ``energy_rate="sampled"`` uses ``ΔV/dt`` instead.

With haptic shared autonomy the UAV reaches ``v⁺ = x2d + dt·F_ref`` instead of ``x2d``:
:func:`storage_rate` is then called with that velocity in ``x2d``'s place
(:func:`~safeteleop.law.authority.reached_velocity`, docs/theory/shared_autonomy.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.validation import FloatArray


class EnergyRate(validation.Choice):
    """Which rate of the storage function the L2 projection balances."""

    #: The paper's continuous-time ``V̇``.
    PAPER = "paper"
    #: The exact per-step change ``ΔV/dt`` of the sampled loop.
    SAMPLED = "sampled"


def default_storage_scale(dt: float, k: float) -> float:
    """Return the paper's storage scale ``k_v = dt/(2k)`` (§IV).

    Parameters
    ----------
    dt : float
        Control period, s.
    k : float
        Gain parameter of the projection.

    Returns
    -------
    float
        ``k_v``.
    """
    return dt / (2.0 * k)


def storage(v: FloatArray, k_v: ArrayLike) -> FloatArray:
    """Return ``V = (k_v/2)‖v‖²``.

    Parameters
    ----------
    v : numpy.ndarray
        Velocity ``(..., m)``, m/s.
    k_v : array_like
        Storage scale.

    Returns
    -------
    numpy.ndarray
        Stored energy ``(...)`` (units of (m/s)²·s, as in the paper).

    """
    return 0.5 * np.asarray(k_v) * np.sum(v * v, axis=-1)


def storage_rate(
    x2d: FloatArray,
    v: FloatArray,
    k_v: ArrayLike,
    dt: ArrayLike,
    energy_rate: EnergyRate = EnergyRate.PAPER,
) -> FloatArray:
    """Return ``V̇`` (paper) or ``ΔV/dt`` (sampled) for the closed loop.

    Parameters
    ----------
    x2d, v : numpy.ndarray
        Commanded and actual velocity ``(..., m)``, m/s.
    k_v : array_like
        Storage scale.
    dt : array_like
        Control period, s.
    energy_rate : EnergyRate
        Which rate.

    Returns
    -------
    numpy.ndarray
        The rate ``(...)``.

    """
    if energy_rate is EnergyRate.PAPER:
        return np.asarray(k_v) / np.asarray(dt) * np.sum(v * (x2d - v), axis=-1)
    return (
        0.5
        * np.asarray(k_v)
        / np.asarray(dt)
        * (np.sum(x2d * x2d, axis=-1) - np.sum(v * v, axis=-1))
    )
