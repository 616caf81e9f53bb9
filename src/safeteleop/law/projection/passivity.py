r"""The passivity projection, the baseline (paper §III-C, eq. old_passivity).

Strict output passivity of the quadrotor loop from ``x2d`` to ``F``,
``x2dᵀF ≥ V̇ + k‖F‖²``, is the ball

.. math::

    \Bigl\lVert F - \frac{x_{2d}}{2k} \Bigr\rVert^2 \le
    \frac{\lVert x_{2d} \rVert^2}{4k^2} - \frac{\dot V}{k}
    = \frac{1}{4k^2}\Bigl(\lVert x_{2d}\rVert^2 - \frac{4 k k_v}{\Delta t} v^T x_{2d}
      + \frac{4 k k_v}{\Delta t} \lVert v \rVert^2\Bigr),

non-empty for every state iff ``0 ≤ k k_v/Δt ≤ 1``. ``F`` is the Euclidean
projection of ``F_ref`` on it. Its centre is ``x2d/(2k)``, not the origin, so
``F`` can be non-zero while ``F_ref = 0`` — the drawback the paper names.

With ``authority="shared"`` (haptic shared autonomy) the storage rate is taken along the
CBF-filtered loop, ``x2d`` replaced by ``v⁺ = x2d + Δt F_ref`` in ``V̇``
(docs/theory/shared_autonomy.md, §2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law import limits
from safeteleop.law.authority import Authority, reached_velocity
from safeteleop.law.projection.storage import EnergyRate, storage_rate
from safeteleop.validation import FloatArray


def passivity_ball(
    x2d: FloatArray,
    v: FloatArray,
    k: ArrayLike,
    k_v: ArrayLike,
    dt: ArrayLike,
    energy_rate: EnergyRate = EnergyRate.PAPER,
    reached: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Return the centre ``(..., m)`` and squared radius ``(...)`` of the passivity ball.

    Parameters
    ----------
    x2d, v : numpy.ndarray
        Commanded and actual velocity ``(..., m)``, m/s.
    k : array_like
        Passivity gain, > 0.
    k_v : array_like
        Storage scale.
    dt : array_like
        Control period, s.
    energy_rate : EnergyRate
        The storage rate the supply must cover: the paper's ``V̇`` or the sampled
        loop's exact ``ΔV/dt`` (:mod:`safeteleop.law.projection.storage`).
    reached : numpy.ndarray, optional
        The velocity the UAV reaches in the period
        (:func:`~safeteleop.law.authority.reached_velocity`; default ``x2d``).

    Returns
    -------
    tuple of numpy.ndarray
        ``(centre, radius²)``; the radius² may be slightly negative from rounding (and
        negative with shared autonomy where the filter injects energy).

    """
    k = np.asarray(k)
    centre = x2d / (2.0 * k[..., None])
    radius_sq = (
        np.sum(centre * centre, axis=-1)
        - storage_rate(x2d if reached is None else reached, v, k_v, dt, energy_rate) / k
    )
    return centre, radius_sq


def passivity_projection_unchecked(
    F_ref: FloatArray,
    x2d: FloatArray,
    v: FloatArray,
    k: ArrayLike,
    k_v: ArrayLike,
    dt: ArrayLike,
    energy_rate: EnergyRate = EnergyRate.PAPER,
    authority: Authority = Authority.OPERATOR,
) -> FloatArray:
    """Return the projected force for checked inputs (the pure-NumPy path).

    Parameters
    ----------
    F_ref : numpy.ndarray
        Reference force ``(..., m)``, m/s².
    x2d, v : numpy.ndarray
        Commanded and actual velocity ``(..., m)``, m/s.
    k, k_v, dt : array_like
        Parameters, checked.
    energy_rate : EnergyRate
        As for :func:`passivity_ball`.
    authority : Authority
        Who flies the UAV (:mod:`safeteleop.law.authority`).

    Returns
    -------
    numpy.ndarray
        ``F``, m/s².

    """
    centre, radius_sq = passivity_ball(
        x2d, v, k, k_v, dt, energy_rate, reached_velocity(x2d, F_ref, dt, authority)
    )
    radius = np.sqrt(np.maximum(radius_sq, 0.0))
    offset = F_ref - centre
    distance = np.sqrt(np.sum(offset * offset, axis=-1))
    outside = distance > radius
    scale = np.where(outside, radius / np.where(outside, distance, 1.0), 1.0)
    return centre + offset * scale[..., None]


def passivity_projection(
    F_ref: ArrayLike,
    x2d: ArrayLike,
    v: ArrayLike,
    k: ArrayLike,
    k_v: ArrayLike,
    dt: ArrayLike,
    energy_rate: EnergyRate | str = EnergyRate.PAPER,
    authority: Authority | str = Authority.OPERATOR,
) -> FloatArray:
    """Project ``F_ref`` on the strict-output-passivity ball (paper eq. Passivity).

    Parameters
    ----------
    F_ref : array_like
        Reference force ``(m,)`` or ``(..., m)``, m/s².
    x2d, v : array_like
        Commanded and UAV velocity, m/s.
    k : float or array_like
        Passivity gain, > 0 (the loop's L2 gain is at most 1/k).
    k_v : float or array_like
        Storage scale, >= 0; the paper uses ``dt/(2k)``.
    dt : float or array_like
        Control period in seconds, > 0.
    energy_rate : {"paper", "sampled"}
        The paper's ``V̇`` or the sampled loop's exact ``ΔV/dt``: with ``"sampled"``,
        on the deadbeat loop, ``Σ (Fᵀx2d − k‖F‖²)dt ≥ V_N − V_0`` holds exactly over
        every prefix (strict output passivity, hence an L2 gain of at most ``1/k``).
    authority : {"operator", "shared"}
        Who flies the UAV: with ``"shared"`` the storage rate is taken along the
        CBF-filtered loop (:mod:`safeteleop.law.authority`); where the ball is empty the
        force is its centre ``x2d/(2k)``, the nearest to passive.

    Returns
    -------
    numpy.ndarray
        ``F``, the closest force to ``F_ref`` in the ball, m/s².

    Raises
    ------
    ValueError
        On non-finite or mis-shaped input, ``k <= 0``, ``dt <= 0``, ``k_v < 0``,
        or ``k*k_v/dt`` outside ``[0, 1]`` (paper rate) or ``[0, 1/2]`` (sampled rate,
        where the ball is ``‖x2d‖²(1/(4k²) − k_v/(2k dt)) + k_v‖v‖²/(2k dt)`` in radius²).

    """
    from safeteleop.law.kernels import compiled, one_sample  # Numba: on the first call

    fast = one_sample.projection(
        compiled.METHOD_PASSIVITY, F_ref, x2d, v, 0.0, k, k_v, dt, 0.0, energy_rate, authority
    )
    if fast is not None:
        return fast[0]
    rate = EnergyRate.parse(energy_rate)
    who = Authority.parse(authority)
    force, command, velocity, gain, scale, period = validation.projection_inputs(
        F_ref, x2d, v, k, k_v, dt
    )
    limits.check_ratio("passivity", rate, gain, scale, period)
    return passivity_projection_unchecked(force, command, velocity, gain, scale, period, rate, who)
