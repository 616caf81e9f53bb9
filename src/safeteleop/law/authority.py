r"""Who flies the UAV: the person (the paper) or the person through the CBF (shared autonomy).

The paper keeps the person in full authority (haptic shared control): the UAV flies the
reference controller ``u_ref = (x2d − v)/dt`` of the person's command, and the CBF only
makes the cue. Its stated future work, haptic *shared autonomy*, lets the CBF modify the
command: the UAV flies ``u_cbf = u_ref + F_ref``, so the safe set is forward invariant for
any command, and on the sampled (deadbeat) loop it reaches

.. math::  v^+ = x_{2d} + \Delta t\, F_{ref}

instead of ``x2d``. The station sends that velocity as the command, so every plant, link
and UAV flies it unchanged. The projections keep their form: the storage function
``V = (k_v/2)‖v‖²`` and the person's supply ``‖x2d‖²/(2k)`` are the same, only the
storage's rate is taken along the modified loop (``x2d`` replaced by ``v⁺`` in
:func:`~safeteleop.law.projection.storage.storage_rate`). The L2 ball is then empty where the
filter injects more energy than the person supplied and the UAV held; there the
rendered force is zero and the tank carries the deficit as a debt (a negative energy),
repaid before any force is rendered again. The derivation, its feasibility theorem and
the guarantee this gives are in ``docs/theory/shared_autonomy.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.validation import FloatArray


class Authority(validation.Choice):
    """Who flies the UAV."""

    #: The paper: the UAV flies the person's command; the CBF only makes the cue.
    OPERATOR = "operator"
    #: Haptic shared autonomy: the UAV flies the CBF-filtered command.
    SHARED = "shared"


def reached_velocity(
    x2d: FloatArray, F_ref: FloatArray, dt: ArrayLike, authority: Authority = Authority.OPERATOR
) -> FloatArray:
    """Return the velocity the UAV reaches in one period: ``x2d``, or ``x2d + dt·F_ref``.

    On the sampled loop with the deadbeat reference controller, the velocity after one
    period is the command the UAV flies: the person's ``x2d`` (operator authority) or the
    CBF-filtered ``x2d + dt·F_ref`` (shared autonomy). It is also the command the station
    sends.

    Parameters
    ----------
    x2d, F_ref : numpy.ndarray
        The person's command (m/s) and the CBF reference force (m/s²), ``(..., m)``.
    dt : array_like
        Control period, s.
    authority : Authority
        Who flies the UAV.

    Returns
    -------
    numpy.ndarray
        ``(..., m)``, m/s (``x2d`` itself with operator authority).
    """
    if authority is Authority.OPERATOR:
        return x2d
    return x2d + np.asarray(dt)[..., None] * F_ref


def check_shared_gains(K: tuple[float, float], dt: float) -> tuple[float, float]:
    """Refuse CBF gains and a period outside shared autonomy's safety theorem.

    Theorems 3 and 4 (docs/theory/shared_autonomy.md §4) keep the UAV out of every
    obstacle when ``s² + k1 s + k0 = (s + λ1)(s + λ2)`` has real roots ``−λ1, −λ2 < 0``
    (``k1² ≥ 4 k0``), ``dt·k1 ≤ 2``, and for one ordering of the roots
    ``1 − λ2 dt − λ1 k1 dt²/2 ≥ 0``. With complex roots the filtered UAV overshoots:
    ``K = (4, 1)`` flies 0.45 m into a wall.

    Parameters
    ----------
    K : pair of float
        ``(k0, k1)``, both > 0 (checked).
    dt : float
        Control period, s (> 0, checked).

    Returns
    -------
    tuple of float
        ``(λ1, λ2)``, the ordering that satisfies the theorem.

    Raises
    ------
    ValueError
        Naming ``K`` (or ``dt``) and the condition that fails.
    """
    k0, k1 = K
    discriminant = k1 * k1 - 4.0 * k0
    if discriminant < 0.0:
        raise ValueError(
            f"K must give s² + k1·s + k0 real roots (k1² >= 4·k0) with shared autonomy: "
            f"complex roots overshoot the obstacle; got K = ({k0:g}, {k1:g}), "
            f"k1² − 4·k0 = {discriminant:g} (e.g. k1 = {2.0 * np.sqrt(k0):g} for this k0)"
        )
    if dt * k1 > 2.0:
        raise ValueError(
            f"K and dt must satisfy dt·k1 <= 2 with shared autonomy (the sampled filter "
            f"overshoots otherwise); got dt·k1 = {dt * k1:g} (K = ({k0:g}, {k1:g}), "
            f"dt = {dt:g} s)"
        )
    root = np.sqrt(discriminant)
    roots = ((k1 - root) / 2.0, (k1 + root) / 2.0)
    for lam1, lam2 in (roots, roots[::-1]):
        if 1.0 - lam2 * dt - lam1 * k1 * dt * dt / 2.0 >= 0.0:
            return float(lam1), float(lam2)
    raise ValueError(
        f"K and dt must satisfy 1 − λ2·dt − λ1·k1·dt²/2 >= 0 for an ordering of the roots "
        f"λ = {roots[0]:g}, {roots[1]:g} with shared autonomy (the sampled UAV leaves the "
        f"safe set otherwise); got K = ({k0:g}, {k1:g}), dt = {dt:g} s: use a smaller dt"
    )


def limit_command(command: ArrayLike, F_ref: ArrayLike, limit: float) -> FloatArray:
    """Return the velocity command bounded to ``‖command‖ ≤ limit`` (m/s), batch-first.

    A command within the limit is returned as it is. A faster one keeps its component
    along the CBF's correction ``F_ref`` where that component points away from the
    obstacle (up to the limit) and loses speed across it, so that with one active
    constraint the filter's constraint still holds (Theorems 3 and 4 of
    ``docs/theory/shared_autonomy.md`` hold for any tangential acceleration); without a
    correction it is scaled down. A slower command moves the storage less than the
    projection assumed, so the sampled L2 inequality still holds. Non-finite rows give
    zero (the watchdogs' safe state).

    Parameters
    ----------
    command : array_like
        The velocity command ``(..., m)``, m/s.
    F_ref : array_like
        The CBF reference force of the same step ``(..., m)``, m/s².
    limit : float
        The largest speed, m/s (> 0).

    Returns
    -------
    numpy.ndarray
        The bounded command, same shape.
    """
    w = np.asarray(command, dtype=np.float64)
    correction = np.broadcast_to(np.asarray(F_ref, dtype=np.float64), w.shape)
    with np.errstate(all="ignore"):
        finite = np.all(np.isfinite(w), axis=-1) & np.all(np.isfinite(correction), axis=-1)
        w = np.where(finite[..., None], w, 0.0)
        scale = np.max(np.abs(w), axis=-1, keepdims=True)  # norms without overflow
        speed = scale[..., 0] * np.linalg.norm(w / np.where(scale > 0, scale, 1.0), axis=-1)
        fast = speed > limit
        if not fast.any():
            return w
        c_scale = np.max(np.abs(correction), axis=-1, keepdims=True)
        unit = correction / np.where(c_scale > 0, c_scale, 1.0)
        length = np.linalg.norm(unit, axis=-1, keepdims=True)
        unit = np.where(length > 0, unit / np.where(length > 0, length, 1.0), 0.0)
        along = np.maximum(np.sum(w * unit, axis=-1, keepdims=True), 0.0)  # away from it
        kept = np.minimum(along, limit)
        rest = w - along * unit
        rest_speed = np.linalg.norm(rest, axis=-1, keepdims=True)
        room = np.sqrt(np.maximum(limit * limit - kept * kept, 0.0))
        shrink = np.minimum(1.0, room / np.where(rest_speed > 0, rest_speed, 1.0))
        bounded = kept * unit + rest * shrink
        bounded = np.where(np.all(np.isfinite(bounded), axis=-1)[..., None], bounded, 0.0)
    return np.where(fast[..., None], bounded, w)
