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

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.validation import FloatArray

#: Distance (m) below which a query counts as "at the centre" of a round shape,
#: where the signed distance has no gradient.
CENTRE_TOLERANCE = 1e-12


class BarrierKind(enum.IntEnum):
    """Codes of the shapes in the packed form read by the compiled kernels."""

    HALF_SPACE = 0
    SPHERE = 1
    VERTICAL_CYLINDER = 2


@runtime_checkable
class Barrier(Protocol):
    """What the CBF filter needs of a barrier ``h(p)``."""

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
        """Return ``(kind, vector (m,), scalar)`` for the compiled kernels."""
        ...


@dataclass(frozen=True)
class HalfSpace:
    """Half-space ``h(p) = normalᵀ p + offset`` (the paper's ``A_h, B_h``).

    The paper's wall is ``HalfSpace(normal=(0, -1), offset=4)``: safe for
    ``y <= 4``. The normal is used as given; a unit normal makes ``h`` the
    signed distance to the plane.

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
        vector = validation.vectors("normal", normal)
        if vector.ndim != 1:
            raise ValueError(f"normal must be a single vector (m,), got shape {vector.shape}")
        if not np.any(vector):
            raise ValueError("normal must not be the zero vector")
        vector = vector.copy()
        vector.setflags(write=False)
        object.__setattr__(self, "normal", vector)
        object.__setattr__(self, "offset", validation.real("offset", offset))

    @property
    def dim(self) -> int:
        """Position dimension m."""
        return int(self.normal.shape[0])

    def value(self, p: ArrayLike) -> FloatArray:
        """Return ``h(p)``, shape ``(...)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres.

        Returns
        -------
        numpy.ndarray
            Signed value of the barrier.

        """
        return validation.vectors("p", p, self.dim) @ self.normal + self.offset

    def gradient(self, p: ArrayLike) -> FloatArray:
        """Return ``∇h(p) = normal``, shape ``(..., m)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres.

        Returns
        -------
        numpy.ndarray
            The gradient, broadcast to the batch.

        """
        position = validation.vectors("p", p, self.dim)
        return np.broadcast_to(self.normal, position.shape).copy()

    def hessian(self, p: ArrayLike) -> FloatArray:
        """Return ``∇²h(p) = 0``, shape ``(..., m, m)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres.

        Returns
        -------
        numpy.ndarray
            Zeros.

        """
        position = validation.vectors("p", p, self.dim)
        return np.zeros((*position.shape, self.dim))

    def curvature(self, p: ArrayLike, v: ArrayLike) -> FloatArray:
        """Return ``vᵀ∇²h v = 0``, shape ``(...)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres.
        v : array_like
            Velocity ``(..., m)`` in m/s.

        Returns
        -------
        numpy.ndarray
            Zeros of the broadcast batch shape.

        """
        position = validation.vectors("p", p, self.dim)
        velocity = validation.vectors("v", v, self.dim)
        return np.zeros(validation.batch_shape(p=position, v=velocity))

    def packed(self, m: int) -> tuple[BarrierKind, FloatArray, float]:
        """Return ``(kind, normal, offset)`` for the compiled kernels.

        Parameters
        ----------
        m : int
            Position dimension.

        Returns
        -------
        tuple
            Packed description.

        """
        return BarrierKind.HALF_SPACE, self.normal.copy(), self.offset


def _radius(name: str, radius: float) -> float:
    return validation.positive(name, radius)


@dataclass(frozen=True)
class Sphere:
    """Ball obstacle with signed distance ``h(p) = ‖p − center‖ − radius``.

    Undefined at the centre, where a query raises :class:`ValueError`.

    Parameters
    ----------
    center : array_like
        Centre ``(m,)`` in metres.
    radius : float
        Radius in metres, > 0.

    """

    center: FloatArray
    radius: float

    def __init__(self, center: ArrayLike, radius: float) -> None:
        vector = validation.vectors("center", center)
        if vector.ndim != 1:
            raise ValueError(f"center must be a single vector (m,), got shape {vector.shape}")
        vector = vector.copy()
        vector.setflags(write=False)
        object.__setattr__(self, "center", vector)
        object.__setattr__(self, "radius", _radius("radius", radius))

    @property
    def dim(self) -> int:
        """Position dimension m."""
        return int(self.center.shape[0])

    def _offset(self, p: ArrayLike) -> tuple[FloatArray, FloatArray]:
        delta = validation.vectors("p", p, self.dim) - self.center
        distance = np.linalg.norm(delta, axis=-1)
        if np.any(distance <= CENTRE_TOLERANCE):
            raise ValueError(
                f"p must not be at the centre {self.center.tolist()} of the sphere: "
                "the signed distance has no gradient there"
            )
        return delta, distance

    def value(self, p: ArrayLike) -> FloatArray:
        """Return ``h(p) = ‖p − c‖ − r``, shape ``(...)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres.

        Returns
        -------
        numpy.ndarray
            Signed distance to the surface.

        """
        delta = validation.vectors("p", p, self.dim) - self.center
        return np.linalg.norm(delta, axis=-1) - self.radius

    def gradient(self, p: ArrayLike) -> FloatArray:
        """Return ``∇h = (p − c)/‖p − c‖``, shape ``(..., m)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres, not at the centre.

        Returns
        -------
        numpy.ndarray
            Outward unit normal.

        """
        delta, distance = self._offset(p)
        return delta / distance[..., None]

    def hessian(self, p: ArrayLike) -> FloatArray:
        """Return ``∇²h = (I − n nᵀ)/‖p − c‖``, shape ``(..., m, m)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres, not at the centre.

        Returns
        -------
        numpy.ndarray
            Hessian of the signed distance.

        """
        delta, distance = self._offset(p)
        normal = delta / distance[..., None]
        outer = normal[..., :, None] * normal[..., None, :]
        return (np.eye(self.dim) - outer) / distance[..., None, None]

    def curvature(self, p: ArrayLike, v: ArrayLike) -> FloatArray:
        """Return ``vᵀ∇²h v = (‖v‖² − (nᵀv)²)/‖p − c‖``, shape ``(...)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres, not at the centre.
        v : array_like
            Velocity ``(..., m)`` in m/s.

        Returns
        -------
        numpy.ndarray
            The curvature term of ``L_f² h``.

        """
        delta, distance = self._offset(p)
        velocity = validation.vectors("v", v, self.dim)
        radial = np.sum(delta * velocity, axis=-1) / distance
        return (np.sum(velocity * velocity, axis=-1) - radial**2) / distance

    def packed(self, m: int) -> tuple[BarrierKind, FloatArray, float]:
        """Return ``(kind, center, radius)`` for the compiled kernels.

        Parameters
        ----------
        m : int
            Position dimension.

        Returns
        -------
        tuple
            Packed description.

        """
        return BarrierKind.SPHERE, self.center.copy(), self.radius


@dataclass(frozen=True)
class VerticalCylinder:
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

    def __init__(self, center_xy: ArrayLike, radius: float) -> None:
        vector = validation.vectors("center_xy", center_xy, 2)
        if vector.ndim != 1:
            raise ValueError(f"center_xy must be a single vector (2,), got shape {vector.shape}")
        vector = vector.copy()
        vector.setflags(write=False)
        object.__setattr__(self, "center_xy", vector)
        object.__setattr__(self, "radius", _radius("radius", radius))

    @property
    def dim(self) -> None:
        """Any position dimension m >= 2."""
        return None

    def _offset(self, p: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        position = validation.vectors("p", p)
        if position.shape[-1] < 2:
            raise ValueError(f"p must have last dimension >= 2, got shape {position.shape}")
        delta = np.zeros_like(position)
        delta[..., :2] = position[..., :2] - self.center_xy
        distance = np.linalg.norm(delta, axis=-1)
        return position, delta, distance

    def _checked_offset(self, p: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        position, delta, distance = self._offset(p)
        if np.any(distance <= CENTRE_TOLERANCE):
            raise ValueError(
                f"p must not be on the axis {self.center_xy.tolist()} of the cylinder: "
                "the signed distance has no gradient there"
            )
        return position, delta, distance

    def value(self, p: ArrayLike) -> FloatArray:
        """Return ``h(p)``, shape ``(...)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres, m >= 2.

        Returns
        -------
        numpy.ndarray
            Horizontal signed distance to the surface.

        """
        return self._offset(p)[2] - self.radius

    def gradient(self, p: ArrayLike) -> FloatArray:
        """Return ``∇h``: the horizontal outward normal, shape ``(..., m)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres, not on the axis.

        Returns
        -------
        numpy.ndarray
            Unit normal with zero vertical component.

        """
        _, delta, distance = self._checked_offset(p)
        return delta / distance[..., None]

    def hessian(self, p: ArrayLike) -> FloatArray:
        """Return ``∇²h = (P − n nᵀ)/d`` with ``P`` the horizontal projector.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres, not on the axis.

        Returns
        -------
        numpy.ndarray
            Hessian ``(..., m, m)``.

        """
        position, delta, distance = self._checked_offset(p)
        m = position.shape[-1]
        normal = delta / distance[..., None]
        horizontal = np.zeros((m, m))
        horizontal[0, 0] = horizontal[1, 1] = 1.0
        outer = normal[..., :, None] * normal[..., None, :]
        return (horizontal - outer) / distance[..., None, None]

    def curvature(self, p: ArrayLike, v: ArrayLike) -> FloatArray:
        """Return ``vᵀ∇²h v = (‖v_xy‖² − (nᵀv)²)/d``, shape ``(...)``.

        Parameters
        ----------
        p : array_like
            Position ``(..., m)`` in metres, not on the axis.
        v : array_like
            Velocity ``(..., m)`` in m/s.

        Returns
        -------
        numpy.ndarray
            The curvature term of ``L_f² h``.

        """
        position, delta, distance = self._checked_offset(p)
        velocity = validation.vectors("v", v, position.shape[-1])
        radial = np.sum(delta * velocity, axis=-1) / distance
        planar = np.sum(velocity[..., :2] ** 2, axis=-1)
        return (planar - radial**2) / distance

    def packed(self, m: int) -> tuple[BarrierKind, FloatArray, float]:
        """Return ``(kind, center padded to (m,), radius)`` for the compiled kernels.

        Parameters
        ----------
        m : int
            Position dimension.

        Returns
        -------
        tuple
            Packed description.

        """
        vector = np.zeros(m)
        vector[:2] = self.center_xy
        return BarrierKind.VERTICAL_CYLINDER, vector, self.radius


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
    if isinstance(barriers, Barrier):
        items = (barriers,)
    elif isinstance(barriers, Sequence) and not isinstance(barriers, str):
        items = tuple(barriers)
    else:
        raise ValueError(f"barriers must be a barrier or a sequence of barriers, got {barriers!r}")
    if not items:
        raise ValueError("barriers must contain at least one barrier")
    for index, item in enumerate(items):
        if not isinstance(item, Barrier):
            raise ValueError(f"barriers[{index}] must be a barrier, got {item!r}")
    dims = {item.dim for item in items if item.dim is not None}  # type: ignore[attr-defined]
    if len(dims) > 1:
        raise ValueError(f"barriers must share one position dimension, got {sorted(dims)}")
    return items  # type: ignore[return-value]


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


def pack(barriers: Sequence[Barrier], m: int) -> PackedBarriers:
    """Pack checked barriers for dimension ``m``.

    Parameters
    ----------
    barriers : sequence of Barrier
        Checked barriers.
    m : int
        Position dimension.

    Returns
    -------
    PackedBarriers
        The flat form.

    """
    rows = [barrier.packed(m) for barrier in barriers]
    return PackedBarriers(
        kinds=np.array([int(kind) for kind, _, _ in rows], dtype=np.int64),
        vectors=np.ascontiguousarray(np.stack([vector for _, vector, _ in rows])),
        scalars=np.array([scalar for _, _, scalar in rows], dtype=np.float64),
    )
