r"""The CBF-QP in compiled code: an exact dual active-set method for a few dimensions.

.. math::

    u^* = \arg\min_u \tfrac12 \lVert u - u_{ref} \rVert^2
    \quad \text{s.t.} \quad a_i^T u \ge b_i, \; i = 1 \dots n_b

is solved by the dual method of Goldfarb and Idnani (1983, *Math. Programming* 27), with
the identity Hessian of this QP: start at the unconstrained minimum ``u_ref`` and, while a
row is violated, add the most violated one (its violation scaled by ``‖a_i‖``), stepping
along the part of ``a_p`` outside the span of the active rows and dropping an active row
whose multiplier would turn negative. Each iterate is the optimum of the rows active so
far, the multipliers stay non-negative and the objective rises at every full step, so it
ends, after at most a few steps per row, at the exact optimum, or proves the rows
infeasible. The active rows number at most ``m`` (2-D or 3-D: a handful), so their
orthonormal basis and triangular factor are rebuilt by Gram–Schmidt at every change,
twice orthogonalised.

:func:`solve_dual` returns False where it proves the rows infeasible, or (round-off on a
near-degenerate problem) does not finish within its iterations or finishes with a row
still violated: the caller then takes DAQP's least-violation path
(:func:`safeteleop.law.cbf.filter.solve_qp_daqp`), which handles conflicting rows.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from safeteleop.law.cbf.barriers import SATISFIED_TOLERANCE

#: A row counts as violated below ``-VIOLATED · (1 + |b_i|)`` (DAQP is run at 1e-12).
VIOLATED = 1e-13
#: ``a_p`` lies in the span of the active rows when what is left of it is this small.
DEPENDENT = 1e-12
#: Nearer than this to the span of the active rows (and not in it), ``a_p`` makes the
#: optimum hang on round-off (rows nearly parallel, a corner nearly flat): such a problem
#: is left to DAQP's path, whose tolerances and least-violation fallback decide it.
NEARLY_DEPENDENT = 1e-4
#: Magnitude of ``u_ref`` or ``b`` above which :func:`solve_dual` rescales the problem
#: (DAQP's path's own threshold).
SCALE_FROM = 1e6


# fmt: off
@njit(cache=True, error_model="numpy")
def _factor(A, active, q, Q, R):  # pragma: no cover - compiled
    """Orthonormal basis ``Q[:, :q]`` and triangular ``R[:q, :q]`` of the active rows.

    Modified Gram–Schmidt, each column orthogonalised twice; False if a column is lost
    (the active rows dependent to round-off).
    """
    m = A.shape[1]
    for c in range(q):
        i = int(active[c])
        for j in range(m):
            Q[j, c] = A[i, j]
        for r in range(c):
            R[r, c] = 0.0
        for _ in range(2):
            for r in range(c):
                dot = 0.0
                for j in range(m):
                    dot += Q[j, r] * Q[j, c]
                R[r, c] += dot
                for j in range(m):
                    Q[j, c] -= dot * Q[j, r]
        norm = 0.0
        for j in range(m):
            norm += Q[j, c] * Q[j, c]
        norm = math.sqrt(norm)
        if norm <= DEPENDENT:
            return False
        R[c, c] = norm
        for j in range(m):
            Q[j, c] /= norm
    return True


@njit(cache=True, error_model="numpy")
def _directions(A, p, q, Q, R, z, r):  # pragma: no cover - compiled
    """``z = (I − QQᵀ) a_p`` (the primal step) and ``r = R⁻¹ Qᵀ a_p`` (the dual one).

    ``z`` is orthogonalised twice, so that it is orthogonal to the active rows to
    round-off even where little of ``a_p`` is left. Returns ``zᵀa_p`` (``‖z‖²`` but for
    round-off).
    """
    m = A.shape[1]
    for j in range(m):
        z[j] = A[p, j]
    for c in range(q):
        r[c] = 0.0
    for _ in range(2):
        for c in range(q):
            d = 0.0
            for j in range(m):
                d += Q[j, c] * z[j]
            r[c] += d
            for j in range(m):
                z[j] -= Q[j, c] * d
    for c in range(q - 1, -1, -1):  # back substitution: R r = Qᵀ a_p
        for e in range(c + 1, q):
            r[c] -= R[c, e] * r[e]
        r[c] /= R[c, c]
    along = 0.0
    for j in range(m):
        along += z[j] * A[p, j]
    return along


@njit(cache=True, error_model="numpy")
def _most_violated(A, b, u, norms):  # pragma: no cover - compiled
    """Return the row whose violation, scaled by ``‖a_i‖``, is largest (−1: none is)."""
    worst = -1
    worst_scaled = 0.0
    for i in range(b.shape[0]):
        slack = -b[i]
        for j in range(u.shape[0]):
            slack += A[i, j] * u[j]
        if slack < -VIOLATED * (1.0 + abs(b[i])):
            scaled = slack / norms[i]
            if worst < 0 or scaled < worst_scaled:
                worst, worst_scaled = i, scaled
    return worst


@njit(cache=True, error_model="numpy")
def workspace(nb, m):  # pragma: no cover - compiled
    """Return the scratch of :func:`solve_dual` for ``nb`` rows in ``m`` dimensions.

    Made once per kernel call (one allocation), so that a QP sample allocates nothing.
    """
    return np.empty(workspace_size(nb, m))


@njit(cache=True, error_model="numpy", inline="always")
def workspace_size(nb, m):  # pragma: no cover - compiled
    """Return the length of :func:`workspace`'s array."""
    return nb + (m + 1) * (m + 4) + m + m * (m + 1)


@njit(cache=True, error_model="numpy")
def solve_dual(u_ref, A, b, u, work):  # pragma: no cover - compiled
    """Write ``argmin ½‖u − u_ref‖² s.t. A u ≥ b`` into ``u``; False: not solved here.

    ``u_ref (m,)``, ``A (nb, m)`` (no zero row), ``b (nb,)``, ``work`` the
    :func:`workspace` of ``(nb, m)``; see the module docstring.
    The QP is homogeneous (``u_ref, b → u_ref/s, b/s`` gives ``u*/s``): a large problem
    is solved at the scale of its solution, ``s`` a power of two (nothing rounded), as
    :func:`~safeteleop.law.cbf.filter.solve_qp_daqp` does for DAQP.
    """
    largest = 0.0
    for j in range(u_ref.shape[0]):
        largest = max(largest, abs(u_ref[j]))
    for i in range(b.shape[0]):
        largest = max(largest, b[i])
    if not largest > SCALE_FROM:
        return _solve_unit(u_ref, A, b, u, work)
    s = 2.0 ** math.ceil(math.log2(largest))
    if not _solve_unit(u_ref / s, A, b / s, u, work):
        return False
    for j in range(u.shape[0]):
        u[j] *= s
        if not math.isfinite(u[j]):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _solve_unit(u_ref, A, b, u, work):  # pragma: no cover - compiled
    """:func:`solve_dual` of a problem of moderate magnitude."""
    m = u_ref.shape[0]
    nb = b.shape[0]
    # The scratch, as views of the one array: row norms, the active rows (their indices,
    # as floats) and multipliers, the basis Q and factor R, the two directions.
    o = nb
    norms = work[:o]
    active = work[o : o + m + 1]
    lam = work[o + m + 1 : o + 2 * (m + 1)]
    r = work[o + 2 * (m + 1) : o + 3 * (m + 1)]
    o += 3 * (m + 1)
    z = work[o : o + m]
    o += m
    Q = work[o : o + m * (m + 1)].reshape((m, m + 1))
    o += m * (m + 1)
    R = work[o : o + (m + 1) * (m + 1)].reshape((m + 1, m + 1))
    for i in range(nb):
        norm_sq = 0.0
        for j in range(m):
            norm_sq += A[i, j] * A[i, j]
        if not norm_sq > 0.0:
            return False
        norms[i] = math.sqrt(norm_sq)
    for j in range(m):
        u[j] = u_ref[j]
    q = 0
    for _ in range(4 * nb + 4 * m + 8):
        p = _most_violated(A, b, u, norms)
        if p < 0:
            finite = 0.0
            for j in range(m):
                finite += u[j] * 0.0
            return finite == 0.0 and satisfied(A, b, u)
        lam_p = 0.0
        while True:
            slack = -b[p]
            for j in range(m):
                slack += A[p, j] * u[j]
            if slack >= 0.0:
                break  # the partial steps alone satisfied it: choose again
            along = _directions(A, p, q, Q, R, z, r)
            # The partial step: the largest that keeps every active multiplier >= 0.
            blocking = -1
            partial = math.inf
            for c in range(q):
                if r[c] > 0.0 and lam[c] / r[c] < partial:
                    blocking, partial = c, lam[c] / r[c]
            dependent = along <= (DEPENDENT * norms[p]) ** 2
            if not dependent and along <= (NEARLY_DEPENDENT * norms[p]) ** 2:
                return False  # ill-conditioned: the solution hangs on round-off; DAQP's
            if dependent and blocking < 0:
                # a_p is a non-negative sum of the active rows: the rows are infeasible,
                # or (round-off) a degenerate vertex, more than m rows through the
                # optimum: DAQP decides.
                return False
            full = math.inf if dependent else -slack / along
            t = min(partial, full)
            if not dependent:
                for j in range(m):
                    u[j] += t * z[j]
            for c in range(q):
                lam[c] -= t * r[c]
            lam_p += t
            if t == full:  # a_p joins the active rows
                active[q] = p
                lam[q] = lam_p
                q += 1
                if not _factor(A, active, q, Q, R):
                    return False
                break
            for c in range(blocking, q - 1):  # the blocking row leaves
                active[c] = active[c + 1]
                lam[c] = lam[c + 1]
            q -= 1
            if not _factor(A, active, q, Q, R):
                return False
    return False


@njit(cache=True, error_model="numpy", inline="always")
def satisfied(A, b, u):  # pragma: no cover - compiled
    """Return whether every row is met within the closed forms' own tolerance."""
    for i in range(b.shape[0]):
        slack = -b[i]
        for j in range(u.shape[0]):
            slack += A[i, j] * u[j]
        if slack < -SATISFIED_TOLERANCE * (1.0 + abs(b[i])):
            return False
    return True
# fmt: on


def solve(u_ref: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Return the CBF-QP solution of one sample by :func:`solve_dual`, or None.

    Parameters
    ----------
    u_ref : numpy.ndarray
        ``(m,)`` reference acceleration.
    A : numpy.ndarray
        ``(nb, m)`` rows.
    b : numpy.ndarray
        ``(nb,)`` bounds.

    Returns
    -------
    numpy.ndarray or None
        ``(m,)`` the solution; None where the rows are infeasible or it did not finish.
    """
    u = np.empty(u_ref.shape[0])
    A = np.ascontiguousarray(A, dtype=np.float64)
    solved = solve_dual(
        np.ascontiguousarray(u_ref, dtype=np.float64),
        A,
        np.ascontiguousarray(b, dtype=np.float64),
        u,
        workspace(*A.shape),
    )
    return u if solved else None
