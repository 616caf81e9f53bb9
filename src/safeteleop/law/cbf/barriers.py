r"""Barrier functions ``h(p)`` of position, safe where ``h >= 0``.

For the double integrator (``f = [v; 0]``, ``g = [0; I]``) a barrier of position
has relative degree two and its Lie derivatives are

.. math::

    L_f h = \nabla h^T v, \qquad L_f^2 h = v^T \nabla^2 h\, v, \qquad
    L_g L_f h = \nabla h^T,

so each shape only has to give its value, gradient and the curvature term
``v^T ∇²h v`` (paper §II-B, second-order exponential CBF). Distances are signed
Euclidean distances, so the CBF gains ``K`` mean the same for every shape.

Every method is batch-first: ``p`` and ``v`` are ``(m,)`` or ``(..., m)``.
"""

from __future__ import annotations

import abc
import copy
import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.limits import LARGEST
from safeteleop.validation import FloatArray

#: Distance (m) below which a query counts as "at the centre" of a round shape,
#: where the signed distance has no gradient.
CENTRE_TOLERANCE = 1e-12

#: Relative slack with which a CBF row ``a·u ≥ b`` counts as satisfied when screening
#: (the filters of :mod:`~safeteleop.law.cbf.filter` and :mod:`~safeteleop.law.kernels.compiled`).
SATISFIED_TOLERANCE = 1e-10
#: Shortest normal a half-space accepts (it is normalised).
MIN_NORMAL = 1e-9
#: The largest norm of a half-space's normal (it is normalised; the offset with it).
MAX_NORMAL = 1e9


class BarrierKind(enum.IntEnum):
    """Codes of the shapes in the packed form read by the compiled kernels."""

    HALF_SPACE = 0
    SPHERE = 1
    VERTICAL_CYLINDER = 2


#: Added to a packed kind: the sampled-data constraint (:meth:`Sphere.sampled_curvature`).
SAMPLED_KIND = 8


@runtime_checkable
class Barrier(Protocol):
    """What the CBF filter needs of a barrier ``h(p)``.

    Every method takes a position ``p`` of shape ``(m,)`` or ``(..., m)`` in metres
    (and :meth:`curvature` a velocity ``v`` of the same shape, m/s) and answers for the
    whole batch.
    """

    @property
    def dim(self) -> int | None:
        """Position dimension the barrier is defined for (None: any m >= 2)."""
        ...

    def value(self, p: ArrayLike) -> FloatArray:
        """Return ``h(p)``, shape ``(...)``."""
        ...

    def gradient(self, p: ArrayLike) -> FloatArray:
        """Return ``∇h(p)``, shape ``(..., m)``."""
        ...

    def hessian(self, p: ArrayLike) -> FloatArray:
        """Return ``∇²h(p)``, shape ``(..., m, m)``."""
        ...

    def curvature(self, p: ArrayLike, v: ArrayLike) -> FloatArray:
        """Return ``vᵀ ∇²h(p) v``, shape ``(...)``."""
        ...

    def packed(self, m: int) -> tuple[BarrierKind, FloatArray, float]:
        """Return ``(kind, vector (m,), scalar)`` for the compiled kernels in dimension ``m``."""
        ...


def _frozen_vector(name: str, value: ArrayLike, size: int | None = None) -> FloatArray:
    """Return the read-only copy of a single finite vector argument ``name``."""
    vector = validation.vectors(name, value, size)
    if vector.ndim != 1:
        shape = f"({size},)" if size else "(m,)"
        raise ValueError(f"{name} must be a single vector {shape}, got shape {vector.shape}")
    vector = vector.copy()
    vector.setflags(write=False)
    return vector


@dataclass(frozen=True)
class HalfSpace:
    """Half-space ``h(p) = normalᵀ p + offset`` (the paper's ``A_h, B_h``).

    The paper's wall is ``HalfSpace(normal=(0, -1), offset=4)``: safe for
    ``y <= 4``. Normal and offset are divided by the normal's norm, so ``h`` is the
    signed distance to the plane (the CBF gains mean the same for every shape); a
    normal shorter than 1e-9 is refused. Methods as :class:`Barrier`'s.

    Parameters
    ----------
    normal : array_like
        The gradient of ``h``, shape ``(m,)``, not zero.
    offset : float
        The constant term (m).

    """

    normal: FloatArray
    offset: float

    def __init__(self, normal: ArrayLike, offset: float) -> None:
        given = validation.vectors("normal", normal)
        if not np.any(given):
            raise ValueError("normal must not be the zero vector")
        scale = float(np.linalg.norm(given / np.max(np.abs(given)))) * float(
            np.max(np.abs(given))
        )  # the norm, without overflow or underflow
        if not scale >= MIN_NORMAL:
            raise ValueError(f"normal must have a norm >= {MIN_NORMAL:g}, got {scale:g}")
        if not scale <= MAX_NORMAL:
            raise ValueError(f"normal must have a norm <= {MAX_NORMAL:g}, got {scale:g}")
        shift = validation.real("offset", offset)
        if not abs(shift / scale) <= LARGEST:
            raise ValueError(
                f"offset/|normal| must be at most {LARGEST:g} m (the plane's distance from the "
                f"origin), got {shift / scale:g}"
            )
        object.__setattr__(self, "normal", _frozen_vector("normal", given / scale))
        object.__setattr__(self, "offset", shift / scale)

    @property
    def dim(self) -> int:
        """Position dimension m."""
        return int(self.normal.shape[0])

    def value(self, p: ArrayLike) -> FloatArray:
        """Return ``h(p) = normalᵀ p + offset``, shape ``(...)``."""
        return validation.vectors("p", p, self.dim) @ self.normal + self.offset

    def gradient(self, p: ArrayLike) -> FloatArray:
        """Return ``∇h(p) = normal``, broadcast to the batch, shape ``(..., m)``."""
        position = validation.vectors("p", p, self.dim)
        return np.broadcast_to(self.normal, position.shape).copy()

    def hessian(self, p: ArrayLike) -> FloatArray:
        """Return ``∇²h(p) = 0``, shape ``(..., m, m)``."""
        position = validation.vectors("p", p, self.dim)
        return np.zeros((*position.shape, self.dim))

    def curvature(self, p: ArrayLike, v: ArrayLike) -> FloatArray:
        """Return ``vᵀ∇²h v = 0``, of the broadcast batch shape."""
        position = validation.vectors("p", p, self.dim)
        velocity = validation.vectors("v", v, self.dim)
        return np.zeros(validation.batch_shape(p=position, v=velocity))

    def sampled_curvature(self, p: ArrayLike, v: ArrayLike) -> FloatArray:
        """Return 0: a plane has no curvature, the sampled-data constraint is the same."""
        return self.curvature(p, v)

    def packed(self, m: int) -> tuple[BarrierKind, FloatArray, float]:
        """Return ``(HALF_SPACE, normal, offset)`` for the compiled kernels."""
        return BarrierKind.HALF_SPACE, self.normal.copy(), self.offset

    def inflated(self, margin: float) -> HalfSpace:
        """Return the obstacle grown by ``margin`` (m, >= 0): ``h − margin``.

        With ``margin`` the vehicle's radius, ``h ≥ 0`` of the result means the whole
        airframe is clear of the plane.
        """
        return HalfSpace(self.normal, self.offset - _margin(margin))


def _margin(margin: float) -> float:
    return validation.number("margin", margin, 0.0, maximum=1e6)


class _RoundBarrier(abc.ABC):
    """Signed distance to a round shape in the first ``k`` axes (sphere: all, pole: x, y).

    ``h = ‖q‖ − r`` with ``q`` the offset from the centre in those axes, so
    ``∇h = q/‖q‖`` and ``∇²h = (P − n nᵀ)/‖q‖`` with ``P`` the projector on them.
    Undefined at the centre (on the axis), where the gradient raises ``ValueError``.
    """

    radius: float
    kind: BarrierKind
    _where: str  # where the gradient is undefined, for messages

    def _place(self, name: str, centre: ArrayLike, size: int | None, radius: float) -> None:
        """Set the (frozen) centre field ``name`` and the radius."""
        vector = _frozen_vector(name, centre, size)
        if not np.all(np.abs(vector) <= LARGEST):
            raise ValueError(f"{name} must have every entry at most {LARGEST:g} m, got {centre!r}")
        object.__setattr__(self, name, vector)
        object.__setattr__(
            self, "radius", validation.number("radius", radius, 0.0, strict=True, maximum=LARGEST)
        )

    @abc.abstractmethod
    def _planar(self, m: int) -> int:
        """Return the number of leading axes the distance is measured in."""

    @abc.abstractmethod
    def _centre(self, m: int) -> FloatArray:
        """Return the centre padded to ``(m,)``."""

    def _offset(self, p: ArrayLike, checked: bool = True) -> tuple[FloatArray, FloatArray, int]:
        position = validation.vectors("p", p, getattr(self, "dim", None))
        m = position.shape[-1]
        if m < 2:
            raise ValueError(f"p must have last dimension >= 2, got shape {position.shape}")
        k = self._planar(m)
        delta = np.zeros_like(position)
        delta[..., :k] = position[..., :k] - self._centre(m)[:k]
        distance = np.linalg.norm(delta, axis=-1)
        if checked and np.any(distance <= CENTRE_TOLERANCE):
            raise ValueError(
                f"p must not be {self._where}: the signed distance has no gradient there"
            )
        return delta, distance, k

    def inflated(self, margin: float) -> _RoundBarrier:
        """Return the obstacle grown by ``margin`` (m, >= 0): radius ``r + margin``.

        With ``margin`` the vehicle's radius, ``h ≥ 0`` of the result means the whole
        airframe is clear of the shape.
        """
        grown = copy.copy(self)
        object.__setattr__(grown, "radius", self.radius + _margin(margin))
        return grown

    def value(self, p: ArrayLike) -> FloatArray:
        """Return ``h(p) = ‖q‖ − r``, the signed distance to the surface, shape ``(...)``."""
        return self._offset(p, checked=False)[1] - self.radius

    def gradient(self, p: ArrayLike) -> FloatArray:
        """Return ``∇h = q/‖q‖``, the outward unit normal, shape ``(..., m)``."""
        delta, distance, _ = self._offset(p)
        return delta / distance[..., None]

    def hessian(self, p: ArrayLike) -> FloatArray:
        """Return ``∇²h = (P − n nᵀ)/‖q‖``, shape ``(..., m, m)``."""
        delta, distance, k = self._offset(p)
        m = delta.shape[-1]
        normal = delta / distance[..., None]
        projector = np.diag((np.arange(m) < k).astype(float))
        outer = normal[..., :, None] * normal[..., None, :]
        return (projector - outer) / distance[..., None, None]

    def curvature(self, p: ArrayLike, v: ArrayLike) -> FloatArray:
        """Return ``vᵀ∇²h v = (‖P v‖² − (nᵀv)²)/‖q‖``, the curvature term of ``L_f² h``.

        Computed as ``‖P v − (nᵀv) n‖²/‖q‖``, the squared tangential speed, which is the
        same number without the cancellation of two nearly equal squares (at 1e120 m/s
        their difference would be rounding alone).
        """
        delta, distance, k = self._offset(p)
        velocity = validation.vectors("v", v, delta.shape[-1])
        normal = delta / distance[..., None]
        radial = np.sum(normal * velocity, axis=-1)
        tangential = velocity[..., :k] - radial[..., None] * normal[..., :k]
        return np.sum(tangential * tangential, axis=-1) / distance

    def sampled_curvature(self, p: ArrayLike, v: ArrayLike) -> FloatArray:
        """Return ``−‖v_t‖²/(8r)``: the term of the sampled-data constraint (shared autonomy).

        In place of the curvature credit ``vᵀ∇²h v`` (which lets the UAV accelerate
        towards the surface as it moves along it, exact in continuous time), a demand
        of ``‖v_t‖²/(8r)`` away from it, with ``v_t`` the velocity along the surface (in
        the shape's axes): with it a UAV whose acceleration is held over the period never
        enters the shape, whatever the person commands (docs/theory/shared_autonomy.md,
        Theorem 4).
        """
        delta, distance, k = self._offset(p)
        velocity = validation.vectors("v", v, delta.shape[-1])
        normal = delta / distance[..., None]
        radial = np.sum(normal * velocity, axis=-1)
        tangential = velocity[..., :k] - radial[..., None] * normal[..., :k]
        return -np.sum(tangential * tangential, axis=-1) / (8.0 * self.radius)

    def packed(self, m: int) -> tuple[BarrierKind, FloatArray, float]:
        """Return ``(kind, centre padded to (m,), radius)`` for the compiled kernels."""
        return self.kind, self._centre(m).copy(), self.radius


@dataclass(frozen=True)
class Sphere(_RoundBarrier):
    """Ball obstacle with signed distance ``h(p) = ‖p − center‖ − radius``.

    Undefined at the centre, where a query of the gradient raises :class:`ValueError`.

    Parameters
    ----------
    center : array_like
        Centre ``(m,)`` in metres.
    radius : float
        Radius in metres, > 0.
    """

    center: FloatArray
    radius: float
    kind = BarrierKind.SPHERE

    def __init__(self, center: ArrayLike, radius: float) -> None:
        self._place("center", center, None, radius)

    @property
    def _where(self) -> str:  # type: ignore[override]
        return f"at the centre {self.center.tolist()} of the sphere"

    @property
    def dim(self) -> int:
        """Position dimension m."""
        return int(self.center.shape[0])

    def _planar(self, m: int) -> int:
        return m

    def _centre(self, m: int) -> FloatArray:
        return self.center


@dataclass(frozen=True)
class VerticalCylinder(_RoundBarrier):
    """Infinite vertical pole: signed distance in the horizontal (x, y) plane.

    ``h(p) = ‖(p_x, p_y) − center_xy‖ − radius``; the height (z, when m = 3)
    does not enter. In 2D it is a disc. Undefined on the axis.

    Parameters
    ----------
    center_xy : array_like
        Axis position ``(2,)`` in metres.
    radius : float
        Radius in metres, > 0.
    """

    center_xy: FloatArray
    radius: float
    kind = BarrierKind.VERTICAL_CYLINDER

    def __init__(self, center_xy: ArrayLike, radius: float) -> None:
        self._place("center_xy", center_xy, 2, radius)

    @property
    def _where(self) -> str:  # type: ignore[override]
        return f"on the axis {self.center_xy.tolist()} of the cylinder"

    @property
    def dim(self) -> None:
        """Any position dimension m >= 2."""
        return None

    def _planar(self, m: int) -> int:
        return 2

    def _centre(self, m: int) -> FloatArray:
        centre = np.zeros(m)
        centre[:2] = self.center_xy
        return centre


def _is_barrier(item: object) -> bool:
    """Whether ``item`` is a barrier: a shipped one at once, else by the protocol.

    (A ``runtime_checkable`` protocol's ``isinstance`` walks its attributes on every
    call, tens of microseconds on the one-sample path.)
    """
    return type(item) in (HalfSpace, Sphere, VerticalCylinder) or isinstance(item, Barrier)


def as_barriers(barriers: Barrier | Sequence[Barrier]) -> tuple[Barrier, ...]:
    """Return one barrier or a sequence of them as a non-empty tuple.

    Parameters
    ----------
    barriers : Barrier or sequence of Barrier
        The obstacles.

    Returns
    -------
    tuple of Barrier
        The barriers, checked to share one dimension.

    """
    items: tuple[object, ...]
    if type(barriers) in (list, tuple):  # the usual case, without the protocol's walk
        items = tuple(barriers)  # type: ignore[arg-type]
    elif _is_barrier(barriers):
        items = (barriers,)
    elif isinstance(barriers, Sequence) and not isinstance(barriers, str):
        items = tuple(barriers)
    else:
        raise ValueError(f"barriers must be a barrier or a sequence of barriers, got {barriers!r}")
    if not items:
        raise ValueError("barriers must contain at least one barrier")
    for index, item in enumerate(items):
        if not _is_barrier(item):
            raise ValueError(f"barriers[{index}] must be a barrier, got {item!r}")
    dims = {item.dim for item in items if item.dim is not None}  # type: ignore[attr-defined]
    if len(dims) > 1:
        raise ValueError(f"barriers must share one position dimension, got {sorted(dims)}")
    return items  # type: ignore[return-value]


def inflate(barriers: Sequence[Barrier], margin: float) -> tuple[Barrier, ...]:
    """Return every barrier grown by ``margin`` (m): the vehicle's radius around its centre.

    Every barrier here is a signed distance, so growing it by the airframe's radius
    makes ``h ≥ 0`` mean that the whole airframe is clear.

    Parameters
    ----------
    barriers : sequence of Barrier
        The obstacles (each with an ``inflated`` method).
    margin : float
        The vehicle's radius, m, in ``[0, 1e6]``.

    Returns
    -------
    tuple of Barrier
        The grown barriers (the same ones for a margin of 0).

    Raises
    ------
    ValueError
        For a margin out of range or a barrier that cannot be grown.
    """
    if _margin(margin) == 0.0:
        return tuple(barriers)
    grown = []
    for index, barrier in enumerate(barriers):
        method = getattr(barrier, "inflated", None)
        if method is None:
            raise ValueError(
                f"barriers[{index}] ({type(barrier).__name__}) cannot be grown "
                "by a vehicle radius: it has no inflated(margin) method"
            )
        grown.append(method(margin))
    return tuple(grown)


def barriers_dim(barriers: Sequence[Barrier]) -> int | None:
    """Return the position dimension fixed by ``barriers`` (None if any m works).

    Parameters
    ----------
    barriers : sequence of Barrier
        Checked barriers, e.g. from :func:`as_barriers`.

    Returns
    -------
    int or None
        The common dimension.

    """
    for barrier in barriers:
        if barrier.dim is not None:
            return barrier.dim
    return None


@dataclass(frozen=True)
class PackedBarriers:
    """Barriers as flat arrays for the compiled kernels.

    Attributes
    ----------
    kinds : numpy.ndarray
        ``(nb,)`` int64 codes of :class:`BarrierKind`.
    vectors : numpy.ndarray
        ``(nb, m)`` normals (half-spaces) or centres (round shapes).
    scalars : numpy.ndarray
        ``(nb,)`` offsets (half-spaces) or radii (round shapes).

    """

    kinds: np.ndarray
    vectors: FloatArray
    scalars: FloatArray


def pack(barriers: Sequence[Barrier], m: int, sampled: bool = False) -> PackedBarriers:
    """Pack checked barriers for dimension ``m``.

    Parameters
    ----------
    barriers : sequence of Barrier
        Checked barriers.
    m : int
        Position dimension.
    sampled : bool
        The sampled-data constraint of shared autonomy (kinds offset by
        :data:`SAMPLED_KIND`) instead of the continuous-time CBF.

    Returns
    -------
    PackedBarriers
        The flat form.

    """
    rows = [barrier.packed(m) for barrier in barriers]
    return PackedBarriers(
        kinds=np.array(
            [int(kind) + (SAMPLED_KIND if sampled else 0) for kind, _, _ in rows], dtype=np.int64
        ),
        vectors=np.ascontiguousarray(np.stack([vector for _, vector, _ in rows])),
        scalars=np.array([scalar for _, _, scalar in rows], dtype=np.float64),
    )


def barrier_values(barriers: Sequence[Barrier], p: FloatArray) -> FloatArray:
    """Return ``h_i(p)`` for every barrier, shape ``(..., nb)``.

    Parameters
    ----------
    barriers : sequence of Barrier
        The obstacles.
    p : numpy.ndarray
        Positions ``(..., m)``; a non-finite position (a faulty state) gets NaN values.

    Returns
    -------
    numpy.ndarray
        Barrier values.
    """
    p = np.asarray(p, dtype=float)
    if np.isfinite(p).all():
        return np.stack([np.asarray(b.value(p)) for b in barriers], axis=-1)
    finite = np.all(np.isfinite(p), axis=-1)
    values = np.full((*p.shape[:-1], len(barriers)), np.nan)
    if np.any(finite):
        values[finite] = barrier_values(barriers, p[finite])
    return values
