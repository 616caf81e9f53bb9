"""Argument checks shared by the public kernels and constructors.

Every check raises :class:`ValueError` with a message that names the argument
and the condition it broke, so a user reading the traceback knows what to fix.
Checks run once at the API boundary (or once at construction for the stateful
generators), never inside the compiled hot path.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
E = TypeVar("E", bound=enum.Enum)


def _floats(name: str, value: ArrayLike, what: str) -> FloatArray:
    """``value`` as a float array, or the ValueError that says it is not ``what``."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be {what}, got {value!r}") from error


def finite_rows(*arrays: FloatArray) -> np.ndarray:
    """Return whether every entry of each row is finite in all ``arrays`` ``(N, m)``.

    ``np.isfinite(A).all(axis=1)``, column by column: a reduction over a short last
    axis is ~15x slower in NumPy than the elementwise ``&`` of its columns.
    """
    finite = np.ones(arrays[0].shape[0], dtype=bool)
    for array in arrays:
        for column in range(array.shape[1]):
            finite &= np.isfinite(array[:, column])
    return finite


def vectors(name: str, value: ArrayLike, dim: int | None = None) -> FloatArray:
    """Return ``value`` as a finite float array of vectors, shape ``(..., m)``.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : array_like
        A single vector ``(m,)`` or a batch ``(..., m)``.
    dim : int, optional
        Required length of the last axis.

    Returns
    -------
    numpy.ndarray
        The input as ``float64``.

    """
    array = _floats(name, value, "an array of numbers")
    if array.ndim == 0:
        raise ValueError(f"{name} must be a vector (m,) or a batch (..., m), got a scalar")
    if dim is not None and array.shape[-1] != dim:
        raise ValueError(f"{name} must have last dimension {dim}, got shape {array.shape}")
    if not np.isfinite(array).all():  # the method: no Python wrapper on the hot path
        raise ValueError(f"{name} must be finite, got non-finite entries")
    return array


def scalars(
    name: str, value: ArrayLike, *, minimum: float | None = None, strict: bool = False
) -> FloatArray:
    """Return ``value`` as a finite float array that broadcasts over a batch.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : array_like
        A scalar or an array of scalars of the batch shape ``(...)``.
    minimum : float, optional
        Lower bound on every entry.
    strict : bool
        If true the bound is strict (``> minimum``), else ``>= minimum``.

    Returns
    -------
    numpy.ndarray
        The input, finite, as ``float64``.

    """
    array = _floats(name, value, "a number")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite, got {value!r}")
    if minimum is not None:
        bad = array <= minimum if strict else array < minimum
        if bad.any():
            relation = ">" if strict else ">="
            raise ValueError(f"{name} must be {relation} {minimum:g}, got {value!r}")
    return array


def number(
    name: str,
    value: float,
    minimum: float | None = None,
    strict: bool = False,
    maximum: float | None = None,
) -> float:
    """Return ``value`` as a finite float, at least ``minimum`` and at most ``maximum``.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : float
        The number to check.
    minimum : float, optional
        Lower bound.
    strict : bool
        If true the bound is strict (``> minimum``), else ``>= minimum``.
    maximum : float, optional
        Upper bound (inclusive).

    Returns
    -------
    float
        The checked value.

    """
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        checked = float(value)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a number, got {value!r}") from error
    if not math.isfinite(checked):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if minimum is not None and (checked <= minimum if strict else checked < minimum):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {minimum:g}, got {value!r}")
    if maximum is not None and checked > maximum:
        raise ValueError(f"{name} must be <= {maximum:g}, got {value!r}")
    return checked


def real(name: str, value: float) -> float:
    """Return ``value`` (argument ``name``) as a finite float (:func:`number`)."""
    return number(name, value)


def positive(name: str, value: float) -> float:
    """Return ``value`` (argument ``name``) as a finite float ``> 0`` (:func:`number`)."""
    return number(name, value, 0.0, strict=True)


def nonnegative(name: str, value: float) -> float:
    """Return ``value`` (argument ``name``) as a finite float ``>= 0`` (:func:`number`)."""
    return number(name, value, 0.0)


def bounded(
    default: Any,
    minimum: float | None = 0.0,
    strict: bool = False,
    optional: bool = False,
    maximum: float | None = None,
) -> Any:
    """Return a dataclass field for a number at least ``minimum``, checked by :func:`check_fields`.

    Parameters
    ----------
    default : Any
        The field's default.
    minimum : float, optional
        Lower bound (None: any finite number).
    strict : bool
        Whether ``minimum`` itself is excluded.
    optional : bool
        Whether None is admissible.
    maximum : float, optional
        Upper bound (inclusive); what keeps a file from asking for an hour-long reaction
        time or a gigahertz servo loop.

    Returns
    -------
    dataclasses.Field
        The field, its range in its metadata (read by the configuration layer too).
    """
    return dataclasses.field(
        default=default,
        metadata={"minimum": minimum, "strict": strict, "optional": optional, "maximum": maximum},
    )


def check_fields(instance: Any) -> None:
    """Check every :func:`bounded` field of a frozen dataclass, storing it as a float.

    Parameters
    ----------
    instance : dataclass
        The object being constructed (call from ``__post_init__``).
    """
    for spec in dataclasses.fields(instance):
        if "minimum" not in spec.metadata:
            continue
        value = getattr(instance, spec.name)
        if value is None and spec.metadata["optional"]:
            continue
        object.__setattr__(
            instance,
            spec.name,
            number(
                spec.name,
                value,
                spec.metadata["minimum"],
                spec.metadata["strict"],
                spec.metadata["maximum"],
            ),
        )


def gains(K: Sequence[float], maximum: float | None = None) -> tuple[float, float]:
    """Return the CBF gains ``K = (k0, k1)``, both finite and ``> 0``.

    Parameters
    ----------
    K : sequence of float
        The coefficients of the Hurwitz polynomial ``s^2 + k1 s + k0``.
    maximum : float, optional
        The largest either may be.

    Returns
    -------
    tuple of float
        ``(k0, k1)``.

    """
    try:
        k0, k1 = (float(entry) for entry in K)
    except (TypeError, ValueError) as error:
        raise ValueError(f"K must be a pair (k0, k1) of numbers, got {K!r}") from error
    if not (math.isfinite(k0) and math.isfinite(k1)) or k0 <= 0.0 or k1 <= 0.0:
        raise ValueError(f"K must have both entries finite and > 0 (Hurwitz), got {K!r}")
    if maximum is not None and max(k0, k1) > maximum:
        raise ValueError(f"K must have both entries at most {maximum:g}, got {K!r}")
    return k0, k1


def batch_shape(**arrays: FloatArray) -> tuple[int, ...]:
    """Return the broadcast batch shape of vector arguments, naming them on mismatch.

    Parameters
    ----------
    **arrays : numpy.ndarray
        Vector arguments of shape ``(..., m)`` keyed by their names.

    Returns
    -------
    tuple of int
        The common batch shape ``(...)``.

    """
    dims = {array.shape[-1] for array in arrays.values()}
    if len(dims) > 1:
        shapes = ", ".join(f"{name} {array.shape}" for name, array in arrays.items())
        raise ValueError(f"vector arguments must share the last dimension m, got {shapes}")
    try:
        return np.broadcast_shapes(*(array.shape[:-1] for array in arrays.values()))
    except ValueError as error:
        shapes = ", ".join(f"{name} {array.shape}" for name, array in arrays.items())
        raise ValueError(f"batch shapes do not broadcast: {shapes}") from error


class Choice(enum.Enum):
    """An enumeration an argument names by member or value; :meth:`parse` checks it.

    The argument's name in messages is the class name in snake case
    (``EnergyRate`` → ``energy_rate``).
    """

    @classmethod
    def parse(cls: type[C], value: Any) -> C:
        """Return the member named by ``value`` (a member or its value)."""
        name = re.sub(r"(?<!^)(?=[A-Z])", "_", cls.__name__).lower()
        return member(cls, name, value)


C = TypeVar("C", bound=Choice)


def member(enum_type: type[E], name: str, value: E | str) -> E:
    """Return the member of ``enum_type`` named by ``value`` (a member or its value).

    Parameters
    ----------
    enum_type : type
        The enumeration.
    name : str
        Argument name used in the error message.
    value : enum member or str
        What the caller gave.

    Returns
    -------
    enum member
        The member.
    """
    if isinstance(value, enum_type):
        return value
    try:
        return enum_type(value)
    except ValueError:
        choices = " or ".join(repr(m.value) for m in enum_type)
        raise ValueError(f"{name} must be {choices}, got {value!r}") from None


def projection_inputs(
    F_ref: ArrayLike, x2d: ArrayLike, v: ArrayLike, k: ArrayLike, k_v: ArrayLike, dt: ArrayLike
) -> tuple[FloatArray, ...]:
    """Check the arguments shared by the projections; return them as arrays.

    Parameters
    ----------
    F_ref, x2d, v : array_like
        ``(..., m)`` reference force, command and velocity (finite, one ``m``, batch
        shapes that broadcast).
    k, k_v, dt : array_like
        ``k > 0``, ``k_v >= 0``, ``dt > 0``.

    Returns
    -------
    tuple of numpy.ndarray
        ``(F_ref, x2d, v, k, k_v, dt)``.
    """
    force = vectors("F_ref", F_ref)
    dim = force.shape[-1]
    command = vectors("x2d", x2d, dim)
    velocity = vectors("v", v, dim)
    batch_shape(F_ref=force, x2d=command, v=velocity)
    return (
        force,
        command,
        velocity,
        scalars("k", k, minimum=0.0, strict=True),
        scalars("k_v", k_v, minimum=0.0),
        scalars("dt", dt, minimum=0.0, strict=True),
    )
