r"""The reference force ``F_ref = u_CBF − u_ref`` (paper §III-B).

``u_ref = (x2d − v)/dt`` is the paper's proportional (deadbeat) controller,
eq. (uref); ``u_CBF`` the CBF filter's safe acceleration. ``F_ref`` is zero
whenever the command is already safe, and points where the CBF would push.
Forces are in acceleration units (m/s²), as in the paper.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.cbf.barriers import Barrier
from safeteleop.law.cbf.filter import DEFAULT_K, constraint_rows, project_rows, state_arguments
from safeteleop.validation import FloatArray


def reference_acceleration(x2d: FloatArray, v: FloatArray, dt: ArrayLike) -> FloatArray:
    """Return ``u_ref = (x2d − v)/dt`` (paper eq. uref).

    Parameters
    ----------
    x2d, v : numpy.ndarray
        Commanded and actual velocity ``(..., m)``, m/s.
    dt : array_like
        Control period, s.

    Returns
    -------
    numpy.ndarray
        Reference acceleration, m/s².

    """
    return (x2d - v) / np.asarray(dt)[..., None]


def reference_force(
    p: ArrayLike,
    v: ArrayLike,
    x2d: ArrayLike,
    barriers: Barrier | Sequence[Barrier],
    dt: ArrayLike,
    K: Sequence[float] = DEFAULT_K,
) -> FloatArray:
    """Return ``F_ref = u_CBF − u_ref`` for the command ``x2d``.

    Parameters
    ----------
    p : array_like
        Position ``(m,)`` or ``(..., m)``, metres.
    v : array_like
        Velocity, m/s.
    x2d : array_like
        Commanded velocity, m/s.
    barriers : Barrier or sequence of Barrier
        The obstacles.
    dt : float or array_like
        Control period ``Δt`` in seconds, > 0.
    K : pair of float
        CBF gains ``(k0, k1)``, both > 0.

    Returns
    -------
    numpy.ndarray
        ``F_ref`` of the broadcast batch shape, m/s².

    """
    from safeteleop.law.kernels import one_sample  # Numba: compiled on the first call

    fast = one_sample.cbf(p, v, x2d, True, barriers, dt, K)
    if fast is not None:
        return fast
    period = validation.scalars("dt", dt, minimum=0.0, strict=True)
    items, (k0, k1), (position, velocity, command) = state_arguments(
        barriers, K, period.shape, p=p, v=v, x2d=x2d
    )
    return reference_force_unchecked(
        position, velocity, command, items, np.broadcast_to(period, position.shape[:-1]), k0, k1
    )


def reference_force_unchecked(
    p: FloatArray,
    v: FloatArray,
    x2d: FloatArray,
    barriers: Sequence[Barrier],
    dt: ArrayLike,
    k0: float,
    k1: float,
    sampled: bool = False,
) -> FloatArray:
    """Return ``F_ref`` for checked, broadcast inputs (the pure-NumPy path).

    Parameters
    ----------
    p, v, x2d : numpy.ndarray
        ``(..., m)`` of one batch shape.
    barriers : sequence of Barrier
        Checked barriers.
    dt : array_like
        Control period, s.
    k0, k1 : float
        CBF gains.
    sampled : bool
        The sampled-data constraint of shared autonomy (:func:`~.filter.constraint_rows`).

    Returns
    -------
    numpy.ndarray
        ``F_ref``, m/s².

    """
    u_ref = reference_acceleration(x2d, v, dt)
    A, b = constraint_rows(p, v, barriers, k0, k1, sampled)
    return project_rows(u_ref, A, b) - u_ref
