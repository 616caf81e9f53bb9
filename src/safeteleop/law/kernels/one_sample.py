"""The public kernels' path for one sample: cheap checks, then one compiled call.

A 1 kHz loop calls :func:`~safeteleop.reference_force` and a projection once per
tick on vectors ``(m,)``; their general path (broadcasting, per-argument validation,
NumPy on arrays of two entries) costs ten times a plain NumPy step. Here the common
case — 1-D ``float64`` arrays of one length, shipped barriers, Python or NumPy float
parameters in range — is recognised by type and comparison checks only, and the step
runs in :mod:`~safeteleop.law.kernels.compiled` (the generators' kernels, the same math).

Each function returns ``None`` when its case is not that one, or when the compiled
step reports anything but OK (a non-finite or out-of-range input, a round obstacle's
centre, two active rows that need the QP solver, an overflow): the caller then takes
its general path, which raises the same errors and computes the same results as
before. So every error message is kept, and the two paths agree to round-off (tested).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import numpy as np

from safeteleop.law import limits
from safeteleop.law.authority import Authority
from safeteleop.law.cbf.barriers import Barrier, HalfSpace, Sphere, VerticalCylinder
from safeteleop.law.kernels import compiled
from safeteleop.law.projection.storage import EnergyRate
from safeteleop.validation import FloatArray

_SHIPPED = (HalfSpace, Sphere, VerticalCylinder)
_ARRAY = np.ndarray
_FLOAT = np.dtype(np.float64)
_NUMBERS = (float, int, np.float64)
_RATES = {
    "paper": compiled.RATE_PAPER,
    "sampled": compiled.RATE_SAMPLED,
    EnergyRate.PAPER: compiled.RATE_PAPER,
    EnergyRate.SAMPLED: compiled.RATE_SAMPLED,
}
_SHARED = {
    "operator": 0,
    Authority.OPERATOR: 0,
    "shared": compiled.RATE_SHARED,
    Authority.SHARED: compiled.RATE_SHARED,
}
#: The largest ``k k_v / dt`` by (method, rate code), rounding allowed (the limits' table).
_RATIO = {
    (method, code): limits.ratio_limit(projection, rate) * (1.0 + limits.ROUNDING)
    for method, projection in ((compiled.METHOD_L2, "l2"), (compiled.METHOD_PASSIVITY, "passivity"))
    for code, rate in (
        (compiled.RATE_PAPER, EnergyRate.PAPER),
        (compiled.RATE_SAMPLED, EnergyRate.SAMPLED),
    )
}
#: Packed obstacles by (m, ids); each entry keeps its barriers, so no id is reused.
_PACKED: dict[tuple[int, ...], tuple[tuple[Barrier, ...], np.ndarray, FloatArray, FloatArray]] = {}
_PACKED_SIZE = 64


def vectors_of(shape: tuple[int, ...], a: object, b: object, c: object) -> bool:
    """Whether ``a``, ``b``, ``c`` are float64 arrays of ``shape`` (checks of a few 0.1 µs)."""
    return (
        type(a) is _ARRAY
        and type(b) is _ARRAY
        and type(c) is _ARRAY
        and a.shape == shape
        and b.shape == shape
        and c.shape == shape
        # == not is: an array a compiled kernel made has an equal, not the same, dtype
        and a.dtype == _FLOAT
        and b.dtype == _FLOAT
        and c.dtype == _FLOAT
    )


def _length(a: object, b: object, c: object) -> int:
    """``m`` if the three are 1-D float64 arrays of that length, else 0."""
    if type(a) is not _ARRAY or a.ndim != 1:
        return 0
    shape = a.shape
    return shape[0] if vectors_of(shape, a, b, c) else 0


def _number(value: object) -> bool:
    """Whether ``value`` is a finite float or int (not a bool)."""
    return type(value) in _NUMBERS and math.isfinite(value)  # type: ignore[arg-type]


def _packed(barriers: object, m: int) -> tuple[np.ndarray, FloatArray, FloatArray] | None:
    """Return the compiled kernels' form of shipped ``barriers`` in dimension ``m``, or None."""
    if type(barriers) in _SHIPPED:
        items: tuple[Barrier, ...] = (barriers,)  # type: ignore[assignment]
    elif type(barriers) in (list, tuple) and barriers:
        items = tuple(barriers)  # type: ignore[arg-type]
    else:
        return None
    key = (m, *map(id, items))
    cached = _PACKED.get(key)
    if cached is not None and all(a is b for a, b in zip(cached[0], items, strict=True)):
        return cached[1:]
    for barrier in items:
        if type(barrier) not in _SHIPPED or barrier.dim not in (None, m):
            return None
    if m < 2 and any(type(barrier) is not HalfSpace for barrier in items):
        return None
    rows = [barrier.packed(m) for barrier in items]
    packed = (
        np.array([int(kind) for kind, _, _ in rows], dtype=np.int64),
        np.ascontiguousarray(np.stack([vector for _, vector, _ in rows])),
        np.array([scalar for _, _, scalar in rows], dtype=np.float64),
    )
    if len(_PACKED) >= _PACKED_SIZE:
        _PACKED.clear()
    _PACKED[key] = (items, *packed)
    return packed


def _gains(K: Sequence[float]) -> tuple[float, float] | None:
    """``(k0, k1)`` of a pair of finite numbers > 0, or None."""
    if type(K) not in (tuple, list) or len(K) != 2:
        return None
    k0, k1 = K
    if not (_number(k0) and _number(k1) and k0 > 0.0 and k1 > 0.0):
        return None
    return float(k0), float(k1)


def cbf(
    p: object,
    v: object,
    reference: object,
    is_command: bool,
    barriers: object,
    dt: object,
    K: Sequence[float],
) -> FloatArray | None:
    """``F_ref`` (``reference`` is ``x2d``) or ``u_CBF`` (it is ``u_ref``) of one sample."""
    m = _length(p, v, reference)
    if not m or not (_number(dt) and dt > 0.0):  # type: ignore[operator]
        return None
    gains = _gains(K)
    packed = _packed(barriers, m)
    if gains is None or packed is None:
        return None
    out, status = compiled.filter_one(p, v, reference, is_command, *packed, *gains, float(dt))  # type: ignore[arg-type]
    return out if status == compiled.STATUS_OK else None


def projection(
    method: int,
    F_ref: object,
    x2d: object,
    v: object,
    E: object,
    k: object,
    k_v: object,
    dt: object,
    E_max: object,
    energy_rate: object,
    authority: object = "operator",
) -> tuple[FloatArray, FloatArray] | None:
    """``(F, E_next)`` of the L2 projection or the passivity projection of one sample."""
    m = _length(F_ref, x2d, v)
    rate = _RATES.get(energy_rate) if isinstance(energy_rate, str | EnergyRate) else None
    shared = _SHARED.get(authority) if isinstance(authority, str | Authority) else None
    if not m or rate is None or shared is None or not all(map(_number, (E, k, k_v, dt, E_max))):
        return None
    # Finite numbers (checked above): floats from here on.
    gain, scale, period, energy, capacity = cast(
        "tuple[float, float, float, float, float]", (k, k_v, dt, E, E_max)
    )
    if not (gain > 0.0 and scale >= 0.0 and period > 0.0 and energy >= 0.0 and capacity >= 0.0):
        return None
    ratio = gain * scale / period
    if not 0.0 <= ratio <= _RATIO[(method, rate)]:
        return None
    F, E_next, finite = compiled.project_one(
        F_ref,
        x2d,
        v,
        float(energy),
        method,
        float(gain),
        float(scale),
        float(period),
        float(capacity),
        rate + shared,
    )
    # E_next as the general path gives it for a scalar tank: a NumPy float.
    return (F, cast(FloatArray, np.float64(E_next))) if finite else None
