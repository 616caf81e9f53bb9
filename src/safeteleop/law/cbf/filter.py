r"""The CBF filter: the safe acceleration a CBF controller would apply (paper eq. CBF-QP).

Each barrier ``h_i`` imposes the second-order exponential CBF constraint

.. math::

    \nabla h_i^T u + v^T \nabla^2 h_i\, v + k_0 h_i + k_1 \nabla h_i^T v \ge 0,

written here as a row ``a_iᵀ u ≥ b_i`` with ``a_i = ∇h_i`` and
``b_i = −(vᵀ∇²h_i v + k_0 h_i + k_1 ∇h_iᵀ v)``, and

.. math::

    u_{CBF} = \arg\min_u \tfrac12 \lVert u - u_{ref} \rVert^2
    \quad \text{s.t.} \quad A u \ge b .

How it is solved:

- no row violated at ``u_ref``: ``u_CBF = u_ref``;
- otherwise, if the projection of ``u_ref`` on one violated half-space satisfies
  every other row, it is the optimum (it is optimal for a relaxation of the
  problem and feasible for it): closed form, no solver;
- otherwise the exact dual active-set method of :mod:`safeteleop.law.kernels.qp`
  (Goldfarb–Idnani, compiled; the same in the fused kernels), and where it leaves the
  problem (conflicting rows, or round-off at a degenerate vertex) DAQP, a maintained
  dual active-set solver, with the least-violation fallback below.

Conflicting rows (an empty feasible set, e.g. between two facing walls closer
than the braking distance) get the *least-violation* solution: first the
smallest total squared violation ``s* = argmin ‖s‖²`` over ``A u + s ≥ b``,
then the point closest to ``u_ref`` among those that violate by no more than
``s*``. The result is always finite: where DAQP cannot finish the least-violation
problem (it stalls on a few near-degenerate conflicts), the last converged iterate is
kept, or, failing that, the least-violating of ``u_ref`` and its single-row projections.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import daqp
import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.cbf.barriers import SATISFIED_TOLERANCE, Barrier, as_barriers, barriers_dim
from safeteleop.validation import FloatArray

#: Default CBF gains (k0, k1): a double pole at −1 s⁻¹ (the paper does not give K).
DEFAULT_K = (1.0, 2.0)

#: Weight of ‖u − u_ref‖² against the violation in the least-violation phase.
_LEAST_VIOLATION_REGULARISATION = 1e-8
_LEAST_VIOLATION_ITERATIONS = 30

_DAQP_SETTINGS = {"primal_tol": 1e-12, "dual_tol": 1e-12}
_DAQP_OPTIMAL = (1, 2)


def constraint_rows(
    p: FloatArray,
    v: FloatArray,
    barriers: Sequence[Barrier],
    k0: float,
    k1: float,
    sampled: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """Return the rows ``A (..., nb, m)`` and ``b (..., nb)`` of ``A u ≥ b``.

    Parameters
    ----------
    p : numpy.ndarray
        Checked positions ``(..., m)``.
    v : numpy.ndarray
        Checked velocities ``(..., m)``, same batch shape as ``p``.
    barriers : sequence of Barrier
        Checked barriers.
    k0, k1 : float
        CBF gains.
    sampled : bool
        The sampled-data constraint of shared autonomy: each shape's
        ``sampled_curvature`` in place of its curvature ``vᵀ∇²h v`` (shapes without one
        keep their curvature).

    Returns
    -------
    tuple of numpy.ndarray
        ``(A, b)``.

    """
    gradients = [barrier.gradient(p) for barrier in barriers]
    rows = np.stack(gradients, axis=-2)

    def curvature(barrier: Barrier) -> FloatArray:
        term = getattr(barrier, "sampled_curvature", None) if sampled else None
        return term(p, v) if term is not None else barrier.curvature(p, v)

    bounds = np.stack(
        [
            -(curvature(barrier) + k0 * barrier.value(p) + k1 * np.sum(gradient * v, axis=-1))
            for barrier, gradient in zip(barriers, gradients, strict=True)
        ],
        axis=-1,
    )
    return rows, bounds


def _satisfied(A: FloatArray, b: FloatArray, u: FloatArray) -> np.ndarray:
    slack = np.einsum("...ij,...j->...i", A, u) - b
    return np.all(slack >= -SATISFIED_TOLERANCE * (1.0 + np.abs(b)), axis=-1)


@functools.lru_cache(maxsize=64)
def _daqp_constants(m: int, nb: int) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Identity Hessian, infinite upper bounds, inequality senses (DAQP leaves them intact)."""
    return np.eye(m), np.full(nb, np.inf), np.zeros(nb, dtype=np.int32)


def _least_violation_fallback(u_ref: FloatArray, A: FloatArray, b: FloatArray) -> FloatArray:
    """Among ``u_ref`` and its projections on each row, the one that violates least.

    Only used if DAQP cannot solve the least-violation problem at all; always finite.
    """
    norms = np.maximum(np.sum(A * A, axis=1), 1e-300)
    steps = np.maximum(b - A @ u_ref, 0.0) / norms
    candidates = np.vstack([u_ref, u_ref + steps[:, None] * A])
    violation = np.sum(np.maximum(b[None, :] - candidates @ A.T, 0.0) ** 2, axis=1)
    return np.asarray(candidates[int(np.argmin(violation))], dtype=np.float64)


def solve_qp(u_ref: FloatArray, A: FloatArray, b: FloatArray) -> FloatArray:
    """Return ``argmin ½‖u − u_ref‖² s.t. A u ≥ b`` for one sample.

    The compiled dual active-set method (:func:`safeteleop.law.kernels.qp.solve`), as
    the fused kernels solve it; what it leaves goes to :func:`solve_qp_daqp`.

    Parameters
    ----------
    u_ref : numpy.ndarray
        ``(m,)`` reference acceleration.
    A : numpy.ndarray
        ``(nb, m)`` constraint rows.
    b : numpy.ndarray
        ``(nb,)`` constraint bounds.

    Returns
    -------
    numpy.ndarray
        ``(m,)`` the solution.
    """
    from safeteleop.law.kernels import qp  # Numba: compiled on the first call

    u = qp.solve(u_ref, A, b)
    return u if u is not None else solve_qp_daqp(u_ref, A, b)


def solve_qp_daqp(u_ref: FloatArray, A: FloatArray, b: FloatArray) -> FloatArray:
    """Return :func:`solve_qp`'s solution by DAQP, least violation where infeasible.

    An infeasible problem gets the least-violation solution described in the module
    docstring.

    Parameters
    ----------
    u_ref : numpy.ndarray
        ``(m,)`` reference acceleration.
    A : numpy.ndarray
        ``(nb, m)`` constraint rows.
    b : numpy.ndarray
        ``(nb,)`` constraint bounds.

    Returns
    -------
    numpy.ndarray
        ``(m,)`` the solution.

    """
    # The QP is homogeneous: u -> u/s, b -> b/s leaves its solution u*/s. DAQP's
    # tolerances are absolute, so large problems (up to 1e150 inputs) are solved at the
    # scale of their solution, |u*| <= |u_ref| + max(b, 0) * sqrt(nb) (rows far below it,
    # b << -s, stay inactive); s is a power of two, so the scaling rounds nothing.
    largest = max(max(map(abs, u_ref.tolist())), max(b.tolist()))  # b is never +inf
    if largest > _SCALE_FROM:
        s = 2.0 ** math.ceil(math.log2(largest))
        return s * _solve_unit(u_ref / s, A, b / s)
    return _solve_unit(u_ref, A, b)


#: Magnitude of ``u_ref`` or ``b`` above which :func:`solve_qp_daqp` rescales the problem.
_SCALE_FROM = 1e6


def _solve_unit(u_ref: FloatArray, A: FloatArray, b: FloatArray) -> FloatArray:
    """:func:`solve_qp_daqp` for a problem of moderate magnitude."""
    m = u_ref.shape[0]
    nb = b.shape[0]
    identity, upper, sense = _daqp_constants(m, nb)
    A = np.ascontiguousarray(A)
    x, _, flag, _ = daqp.solve(identity, -u_ref, A, upper, b, sense, **_DAQP_SETTINGS)
    if flag in _DAQP_OPTIMAL:
        return np.asarray(x, dtype=np.float64)
    # Least violation, phase 1: z = (u, s), min ½‖s‖² + ½δ‖u − c‖², A u + s ≥ b, by
    # proximal-point iterations on the centre c (from u_ref), which drive the
    # regularisation's residue in s to round-off: s converges to the unique s*.
    delta = _LEAST_VIOLATION_REGULARISATION
    hessian = np.diag(np.concatenate([np.full(m, delta), np.ones(nb)]))
    stacked = np.ascontiguousarray(np.hstack([A, np.eye(nb)]))
    centre = u_ref
    violation = np.full(nb, np.inf)
    solved = False
    for _ in range(_LEAST_VIOLATION_ITERATIONS):
        linear = np.concatenate([-delta * centre, np.zeros(nb)])
        z, _, flag, _ = daqp.solve(hessian, linear, stacked, upper, b, sense, **_DAQP_SETTINGS)
        if flag not in _DAQP_OPTIMAL:
            break  # keep the last converged centre (DAQP stalls on some near-degenerate ones)
        solved = True
        centre = z[:m]
        previous, violation = violation, np.maximum(b - A @ centre, 0.0)
        if np.max(np.abs(violation - previous)) <= 1e-14 * (1.0 + np.max(violation)):
            break
    if not solved:
        return _least_violation_fallback(u_ref, A, b)
    # Phase 2: the point closest to u_ref that violates each row by no more than that.
    relaxed = b - violation - SATISFIED_TOLERANCE * (1.0 + np.abs(b))
    x, _, flag, _ = daqp.solve(identity, -u_ref, A, upper, relaxed, sense, **_DAQP_SETTINGS)
    if flag not in _DAQP_OPTIMAL:
        return np.asarray(centre, dtype=np.float64)
    return np.asarray(x, dtype=np.float64)


def project_rows(u_ref: FloatArray, A: FloatArray, b: FloatArray) -> FloatArray:
    """Return the batch CBF-QP solution for rows ``A u ≥ b``.

    Parameters
    ----------
    u_ref : numpy.ndarray
        ``(..., m)`` reference accelerations.
    A : numpy.ndarray
        ``(..., nb, m)`` rows.
    b : numpy.ndarray
        ``(..., nb)`` bounds.

    Returns
    -------
    numpy.ndarray
        ``(..., m)`` safe accelerations.

    """
    batch = b.shape[:-1]
    m = A.shape[-1]
    nb = b.shape[-1]
    flat_ref = np.broadcast_to(u_ref, (*batch, m)).reshape(-1, m)
    flat_A = A.reshape(-1, nb, m)
    flat_b = b.reshape(-1, nb)
    deficit = flat_b - np.einsum("nij,nj->ni", flat_A, flat_ref)
    squared = np.sum(flat_A * flat_A, axis=-1)
    if nb == 1:
        step = np.maximum(deficit[:, 0], 0.0) / squared[:, 0]
        return (flat_ref + step[:, None] * flat_A[:, 0, :]).reshape(*batch, m)
    u = flat_ref.copy()
    unresolved = ~_satisfied(flat_A, flat_b, flat_ref)
    for i in range(nb):
        step = np.maximum(deficit[:, i], 0.0) / squared[:, i]
        candidate = flat_ref + step[:, None] * flat_A[:, i, :]
        accept = unresolved & (deficit[:, i] > 0.0) & _satisfied(flat_A, flat_b, candidate)
        u[accept] = candidate[accept]
        unresolved &= ~accept
    for n in np.flatnonzero(unresolved):
        u[n] = solve_qp(flat_ref[n], flat_A[n], flat_b[n])
    return u.reshape(*batch, m)


def safe_acceleration(
    p: ArrayLike,
    v: ArrayLike,
    u_ref: ArrayLike,
    barriers: Barrier | Sequence[Barrier],
    K: Sequence[float] = DEFAULT_K,
) -> FloatArray:
    """Return ``u_CBF``, the acceleration closest to ``u_ref`` that keeps every barrier safe.

    Paper eq. (CBF-QP) with the second-order exponential CBF of every barrier.

    Parameters
    ----------
    p : array_like
        Position ``(m,)`` or ``(..., m)``, metres.
    v : array_like
        Velocity, same shape, m/s.
    u_ref : array_like
        Reference acceleration, same shape, m/s².
    barriers : Barrier or sequence of Barrier
        The obstacles.
    K : pair of float
        CBF gains ``(k0, k1)``, both > 0.

    Returns
    -------
    numpy.ndarray
        ``u_CBF`` of the broadcast batch shape, m/s².

    """
    from safeteleop.law.kernels import one_sample  # Numba: compiled on the first call

    fast = one_sample.cbf(p, v, u_ref, False, barriers, 1.0, K)
    if fast is not None:
        return fast
    items, (k0, k1), (position, velocity, reference) = state_arguments(
        barriers, K, p=p, v=v, u_ref=u_ref
    )
    A, b = constraint_rows(position, velocity, items, k0, k1)
    return project_rows(reference, A, b)


def state_arguments(
    barriers: Barrier | Sequence[Barrier],
    K: Sequence[float],
    extra_shape: tuple[int, ...] = (),
    **vectors: ArrayLike,
) -> tuple[tuple[Barrier, ...], tuple[float, float], list[FloatArray]]:
    """Check the arguments of a public CBF kernel and broadcast its vectors to one batch.

    Parameters
    ----------
    barriers : Barrier or sequence of Barrier
        The obstacles (they fix the dimension m, if any does).
    K : pair of float
        CBF gains.
    extra_shape : tuple of int
        A batch shape the vectors must also broadcast with (a per-sample ``dt``).
    **vectors : array_like
        The ``(..., m)`` arguments by name (``p``, ``v``, …), in order.

    Returns
    -------
    tuple
        The barriers, ``(k0, k1)``, and the vectors broadcast to ``(*batch, m)``.
    """
    items = as_barriers(barriers)
    dim = barriers_dim(items)
    gains = validation.gains(K)
    arrays = {name: validation.vectors(name, value, dim) for name, value in vectors.items()}
    shape = np.broadcast_shapes(validation.batch_shape(**arrays), extra_shape)
    m = next(iter(arrays.values())).shape[-1]
    return items, gains, [np.broadcast_to(array, (*shape, m)) for array in arrays.values()]
