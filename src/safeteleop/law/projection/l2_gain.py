r"""The finite-L2-gain projection with an energy tank (paper §III-D), corrected.

With tank energy ``E >= 0`` the rendered force must satisfy (paper eq. new form)

.. math::

    \lVert F \rVert^2 \le \frac{2}{k}\Bigl(\frac{E}{\Delta t}
        + \frac{\lVert x_{2d} \rVert^2}{2k} - \dot V\Bigr)
    = \frac{1}{k^2}\Bigl(\frac{2kE}{\Delta t} + \lVert x_{2d}\rVert^2
        - \frac{2 k k_v}{\Delta t} v^T x_{2d} + \frac{2 k k_v}{\Delta t}\lVert v\rVert^2\Bigr).

The paper's printed eq. (L2 gain sphere) swaps ``x2ᵀx2d`` and ``x2dᵀx2d``;
this is the form derived from the constraint above, the only one for which the
paper's feasibility condition ``0 ≤ k k_v/Δt ≤ 2`` holds. The ball is centred
at the origin, so ``F = F_ref · min(1, r/‖F_ref‖)``: a thresholding of the
norm in the direction of ``F_ref``. Then the tank (paper eq. tank dynamics,
with the cap of §III-D):

.. math::

    \varepsilon = \frac{\lVert x_{2d}\rVert^2}{2k} - \dot V - \frac{k}{2}\lVert F\rVert^2
    \ \ (\ge -E/\Delta t), \qquad E^+ = \min(E_{max}, E + \Delta t\, \varepsilon).

With ``energy_rate="sampled"`` the exact per-step change ``ΔV/dt`` replaces
``V̇`` (feasible for ``0 ≤ k k_v/Δt ≤ 1``); see :mod:`safeteleop.law.projection.storage`.

With ``authority="shared"`` (haptic shared autonomy, :mod:`safeteleop.law.authority`)
the UAV flies the CBF-filtered command and reaches ``v⁺ = x2d + Δt F_ref``: the storage
rate is taken along that loop, the ball is the same thresholding, and where the ball is
empty (the filter injected more energy than the person supplied) ``F = 0`` and the tank
goes into debt, ``E⁺ = E + Δt (‖x2d‖²/(2k) − V̇) < 0``, repaid before any force is
rendered again (docs/theory/shared_autonomy.md, eqs. (S3)–(S6)).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law import limits
from safeteleop.law.authority import Authority, reached_velocity
from safeteleop.law.projection.storage import EnergyRate, storage_rate
from safeteleop.validation import FloatArray


def l2_bound(input_energy: ArrayLike, k: ArrayLike, V0: ArrayLike, E0: ArrayLike) -> FloatArray:
    """Return the guarantee's right-hand side ``(1/k²)∫‖x2d‖²dt + (2/k)(V(0) + E(0))``.

    Parameters
    ----------
    input_energy : array_like
        ``∫‖x2d‖²dt`` over the run.
    k : array_like
        The gain parameter.
    V0 : array_like
        The storage function at the start.
    E0 : array_like
        The tank's energy at the start.

    Returns
    -------
    numpy.ndarray
        The largest ``∫‖F‖²dt`` the L2 projection allows.
    """
    k = np.asarray(k)
    return np.asarray(input_energy) / k**2 + 2.0 / k * (np.asarray(V0) + np.asarray(E0))


#: Rounding tolerance of a margin, relative to the bound (at least 1): a margin of
#: −1e-15 on a bound of 14 is rounding, not a violation.
MARGIN_RTOL = 1e-9


def l2_holds(margin: ArrayLike, bound: ArrayLike) -> np.ndarray:
    """Return whether the L2 inequality holds: ``margin ≥ −MARGIN_RTOL·max(1, |bound|)``.

    The one test of a margin for every caller (the checks, ``reproduce``, the sweep's
    report), so that rounding in the integrals is never counted as a violation.

    Parameters
    ----------
    margin : array_like
        ``bound − ∫‖F‖²dt``.
    bound : array_like
        :func:`l2_bound`.

    Returns
    -------
    numpy.ndarray
        Booleans (NaN margins: False).
    """
    margin = np.asarray(margin, dtype=float)
    scale = np.maximum(1.0, np.abs(np.asarray(bound, dtype=float)))
    return np.asarray(margin >= -MARGIN_RTOL * scale)


def l2_supply(
    x2d: FloatArray,
    v: FloatArray,
    k: ArrayLike,
    k_v: ArrayLike,
    dt: ArrayLike,
    energy_rate: EnergyRate = EnergyRate.PAPER,
    reached: FloatArray | None = None,
) -> FloatArray:
    """Return the supply ``‖x2d‖²/(2k) − V̇`` that the force and the tank share.

    Parameters
    ----------
    x2d, v : numpy.ndarray
        Commanded and actual velocity ``(..., m)``, m/s.
    k, k_v, dt, energy_rate : array_like, array_like, array_like, EnergyRate
        The gain parameter, the storage scale, the control period (s) and which
        storage rate.
    reached : numpy.ndarray, optional
        The velocity the UAV reaches in the period
        (:func:`~safeteleop.law.authority.reached_velocity`; default ``x2d``, the
        paper's loop).

    Returns
    -------
    numpy.ndarray
        Supply rate ``(...)``.

    """
    return np.sum(x2d * x2d, axis=-1) / (2.0 * np.asarray(k)) - storage_rate(
        x2d if reached is None else reached, v, k_v, dt, energy_rate
    )


def l2_radius_sq(supply: ArrayLike, E: ArrayLike, k: ArrayLike, dt: ArrayLike) -> FloatArray:
    """Return the squared radius of the L2 ball, ``(2/k)(E/dt + supply)``.

    Parameters
    ----------
    supply : array_like
        The supply rate ``(...)`` of :func:`l2_supply`.
    E : array_like
        Tank energy, >= 0 (with shared autonomy a negative energy is a debt).
    k, dt : array_like
        The gain parameter and the control period (s).

    Returns
    -------
    numpy.ndarray
        ``r²`` ``(...)`` (negative where the ball is empty).

    """
    return 2.0 / np.asarray(k) * (np.asarray(E) / np.asarray(dt) + supply)


def l2_projection_unchecked(
    F_ref: FloatArray,
    x2d: FloatArray,
    v: FloatArray,
    E: ArrayLike,
    k: ArrayLike,
    k_v: ArrayLike,
    dt: ArrayLike,
    E_max: ArrayLike,
    energy_rate: EnergyRate,
    authority: Authority = Authority.OPERATOR,
) -> tuple[FloatArray, FloatArray]:
    """Return ``(F, E_next)`` for checked inputs (the pure-NumPy path).

    Parameters
    ----------
    F_ref, x2d, v : numpy.ndarray
        ``(..., m)``: reference force (m/s²), commanded and actual velocity (m/s).
    E, k, k_v, dt, E_max : array_like
        Tank energy and parameters, checked.
    energy_rate : EnergyRate
        Which storage rate.
    authority : Authority
        Who flies the UAV (with shared autonomy the tank can go into debt).

    Returns
    -------
    tuple of numpy.ndarray
        ``F`` ``(..., m)`` and the next tank energy ``(...)``.

    """
    k = np.asarray(k)
    dt = np.asarray(dt)
    E = np.asarray(E)
    supply = l2_supply(x2d, v, k, k_v, dt, energy_rate, reached_velocity(x2d, F_ref, dt, authority))
    radius = np.sqrt(np.maximum(l2_radius_sq(supply, E, k, dt), 0.0))
    norm = np.sqrt(np.sum(F_ref * F_ref, axis=-1))
    outside = norm > radius
    scale = np.where(outside, radius / np.where(outside, norm, 1.0), 1.0)
    force = F_ref * scale[..., None]
    tank_rate = supply - 0.5 * k * np.sum(force * force, axis=-1)
    # ε ≥ −E/dt holds exactly where the ball is not empty; the floor only removes rounding
    # below zero. Where it is empty (shared autonomy only), F = 0 and the debt is kept.
    floor = 0.0 if authority is Authority.OPERATOR else np.minimum(0.0, E + dt * supply)
    E_next = np.minimum(np.maximum(E + dt * tank_rate, floor), E_max)
    return force, E_next


def l2_projection(
    F_ref: ArrayLike,
    x2d: ArrayLike,
    v: ArrayLike,
    E: ArrayLike,
    k: ArrayLike,
    k_v: ArrayLike,
    dt: ArrayLike,
    E_max: ArrayLike,
    energy_rate: EnergyRate | str = "paper",
    authority: Authority | str = "operator",
) -> tuple[FloatArray, FloatArray]:
    """Threshold ``F_ref`` to the finite-L2-gain ball and update the energy tank.

    Paper eq. (new form) and (L2 gain sphere), corrected; tank of §III-D.

    Parameters
    ----------
    F_ref : array_like
        Reference force ``(m,)`` or ``(..., m)``, m/s².
    x2d, v : array_like
        Commanded and UAV velocity, m/s.
    E : float or array_like
        Tank energy before the step, >= 0 (batch shape); with shared autonomy a
        negative energy is a debt.
    k : float or array_like
        Gain parameter, > 0: the loop's L2 gain from ``x2d`` to ``F`` is at most ``1/k``.
    k_v : float or array_like
        Storage scale, >= 0; the paper uses ``dt/(2k)``.
    dt : float or array_like
        Control period in seconds, > 0.
    E_max : float or array_like
        Tank capacity, >= 0; 0 disables the tank.
    energy_rate : {"paper", "sampled"}
        ``"paper"``: the continuous ``V̇``, needs ``k*k_v/dt`` in ``[0, 2]``;
        ``"sampled"``: the exact step change ``ΔV/dt``, needs it in ``[0, 1]``.
    authority : {"operator", "shared"}
        Who flies the UAV: the person's ``x2d`` (the paper) or the CBF-filtered
        ``x2d + dt·F_ref`` (haptic shared autonomy, :mod:`safeteleop.law.authority`).

    Returns
    -------
    F : numpy.ndarray
        The rendered force, parallel to ``F_ref`` with no larger norm, m/s².
    E_next : numpy.ndarray
        The tank energy after the step, in ``[0, E_max]`` (with shared autonomy, a
        debt below 0 where the ball was empty).

    Raises
    ------
    ValueError
        On non-finite or mis-shaped input, ``k <= 0``, ``dt <= 0``, ``k_v < 0``,
        ``E < 0``, ``E_max < 0``, an unknown ``energy_rate`` or ``k*k_v/dt``
        outside the range of the chosen rate.

    """
    from safeteleop.law.kernels import compiled, one_sample  # Numba: on the first call

    fast = one_sample.projection(
        compiled.METHOD_L2, F_ref, x2d, v, E, k, k_v, dt, E_max, energy_rate, authority
    )
    if fast is not None:
        return fast
    rate = EnergyRate.parse(energy_rate)
    who = Authority.parse(authority)
    force, command, velocity, gain, scale, period = validation.projection_inputs(
        F_ref, x2d, v, k, k_v, dt
    )
    # With shared autonomy the tank can hold a debt (a negative energy).
    energy = validation.scalars("E", E, minimum=0.0 if who is Authority.OPERATOR else None)
    capacity = validation.scalars("E_max", E_max, minimum=0.0)
    limits.check_ratio("l2", rate, gain, scale, period)
    return l2_projection_unchecked(
        force, command, velocity, energy, gain, scale, period, capacity, rate, who
    )
