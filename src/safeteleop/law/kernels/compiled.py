"""Numba-compiled haptic step: CBF rows, filter, reference force, projection, tank.

This is the same math as the pure-NumPy modules (:mod:`~safeteleop.law.cbf.barriers`,
:mod:`~safeteleop.law.cbf.filter`, :mod:`~safeteleop.law.cbf.reference_force`,
:mod:`~safeteleop.law.projection.passivity`, :mod:`~safeteleop.law.projection.l2_gain`),
fused into one loop over samples so that a single 1 kHz step costs a few microseconds and a batch
of 10⁵ samples a few milliseconds. Tests hold it equal to the NumPy path.

A sample whose CBF-QP is not resolved by the closed forms (two or more active
rows) is solved in the same loop by the exact dual active-set method of
:mod:`~safeteleop.law.kernels.qp`; only one it leaves (conflicting rows, which want the
least-violation solution) is flagged ``STATUS_NEEDS_QP`` and finished by the caller with
DAQP (:func:`safeteleop.law.cbf.filter.solve_qp_daqp`) and :func:`project_batch`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from safeteleop.law import limits
from safeteleop.law.cbf.barriers import CENTRE_TOLERANCE, SAMPLED_KIND, BarrierKind
from safeteleop.law.kernels.qp import satisfied, solve_dual, workspace, workspace_size

STATUS_OK = 0
STATUS_NEEDS_QP = 1
STATUS_NONFINITE = 2
STATUS_CENTRE = 3
#: Set by the generators, not the kernel: a loop in the safe state, not stepped.
STATUS_PAUSED = 4
#: An input beyond ``MAX_INPUT`` in magnitude, or a step whose result overflowed.
STATUS_OUT_OF_RANGE = 5

#: Largest input magnitude (m, m/s, tank energy) a step computes with
#: (:data:`~safeteleop.law.limits.LIMITS`, "kernel input"). Up to it every square and
#: product of the step stays finite (1e150² = 1e300 < 1.8e308); beyond it the sample is a
#: fault with zero force, never a NaN.
MAX_INPUT = limits.MAX_INPUT

METHOD_RAW = 0
METHOD_PASSIVITY = 1
METHOD_L2 = 2
METHOD_PASSIVITY_TANK = 3

RATE_PAPER = 0
RATE_SAMPLED = 1
#: Added to a rate code: haptic shared autonomy, the UAV flies ``x2d + dt·F_ref``
#: (:mod:`safeteleop.law.authority`): the storage rate along that loop, the tank's debt.
RATE_SHARED = 2

#: Samples per task of the parallel kernel, and the batch size from which it pays off.
_CHUNK = 2048
PARALLEL_FROM = 4 * _CHUNK

_HALF_SPACE = int(BarrierKind.HALF_SPACE)
_SPHERE = int(BarrierKind.SPHERE)
_CYLINDER = int(BarrierKind.VERTICAL_CYLINDER)
_SAMPLED = int(SAMPLED_KIND)


# fmt: off
# Compiled kernels with many array arguments: their signatures and calls are kept
# compact, an argument list on a few lines, as the formatter would give one per line.
@njit(cache=True, error_model="numpy", inline="always")
def _rows(P, V, n, kinds, vectors, scalars, k0, k1, A, b):  # pragma: no cover - compiled
    """Fill rows ``A u >= b`` for sample ``n``; return False at a round shape's centre."""
    m = P.shape[1]
    for i in range(kinds.shape[0]):
        kind = kinds[i]
        # The sampled-data form (shared autonomy, docs/theory/shared_autonomy.md §4): a
        # round shape's curvature credit vᵀ∇²h v becomes a demand of ‖v_t‖²/(8r).
        sampled = kind >= _SAMPLED
        if sampled:
            kind -= _SAMPLED
        if kind == _HALF_SPACE:
            h = scalars[i]
            slope = 0.0
            for j in range(m):
                A[i, j] = vectors[i, j]
                h += vectors[i, j] * P[n, j]
                slope += vectors[i, j] * V[n, j]
            b[i] = -(k0 * h + k1 * slope)
            continue
        planar = m if kind == _SPHERE else 2
        dist_sq = 0.0
        for j in range(planar):
            delta = P[n, j] - vectors[i, j]
            dist_sq += delta * delta
        distance = math.sqrt(dist_sq)
        if distance <= CENTRE_TOLERANCE:
            return False
        radial = 0.0
        for j in range(m):
            if j < planar:
                A[i, j] = (P[n, j] - vectors[i, j]) / distance
                radial += A[i, j] * V[n, j]
            else:
                A[i, j] = 0.0
        # |P v|² − (nᵀv)² as the squared tangential speed: no cancellation of squares.
        tangential_sq = 0.0
        for j in range(planar):
            tangential = V[n, j] - radial * A[i, j]
            tangential_sq += tangential * tangential
        if sampled:
            curvature = -tangential_sq / (8.0 * scalars[i])
        else:
            curvature = tangential_sq / distance
        h = distance - scalars[i]
        b[i] = -(curvature + k0 * h + k1 * radial)
    return True


@njit(cache=True, error_model="numpy")
def constraint_rows_batch(P, V, kinds, vectors, scalars, k0, k1, A, b):  # pragma: no cover
    """Fill ``A (N, nb, m)`` and ``b (N, nb)`` with every sample's rows."""
    for n in range(P.shape[0]):
        _rows(P, V, n, kinds, vectors, scalars, k0, k1, A[n], b[n])


@njit(cache=True, error_model="numpy", inline="always")
def _filter(u_ref, A, b, u, work):  # pragma: no cover - compiled
    """Write the CBF-QP solution into ``u``; return False where DAQP must finish it."""
    m = u_ref.shape[0]
    nb = b.shape[0]
    for j in range(m):
        u[j] = u_ref[j]
    if nb == 1:
        deficit = b[0]
        norm_sq = 0.0
        for j in range(m):
            deficit -= A[0, j] * u_ref[j]
            norm_sq += A[0, j] * A[0, j]
        step = max(deficit, 0.0) / norm_sq
        for j in range(m):
            u[j] = u_ref[j] + step * A[0, j]
        return True
    if satisfied(A, b, u_ref):
        return True
    for i in range(nb):
        deficit = b[i]
        norm_sq = 0.0
        for j in range(m):
            deficit -= A[i, j] * u_ref[j]
            norm_sq += A[i, j] * A[i, j]
        if deficit <= 0.0:
            continue
        step = deficit / norm_sq
        for j in range(m):
            u[j] = u_ref[j] + step * A[i, j]
        if satisfied(A, b, u):
            return True
    return solve_dual(u_ref, A, b, u, work)  # two or more active rows


@njit(cache=True, error_model="numpy", inline="always")
def _project(F_ref, X2D, V, n, E, method, k, k_v, dt, E_max, rate, F):  # pragma: no cover
    """Write the rendered force of sample ``n`` into ``F[n]``; return its next tank energy.

    ``rate`` is ``RATE_PAPER`` or ``RATE_SAMPLED``, plus ``RATE_SHARED`` with shared
    autonomy: the storage rate is then taken along ``v⁺ = x2d + dt·F_ref`` and the L2
    tank keeps a debt where the ball is empty (docs/theory/shared_autonomy.md, (S1),
    (S5)-(S8)).
    """
    m = F_ref.shape[1]
    if method == METHOD_RAW:
        for j in range(m):
            F[n, j] = F_ref[n, j]
        return E
    shared = rate >= RATE_SHARED
    reach = dt if shared else 0.0  # v⁺ = x2d + reach·F_ref
    command_sq = 0.0
    reached_sq = 0.0
    speed_sq = 0.0
    cross = 0.0
    for j in range(m):
        reached = X2D[n, j] + reach * F_ref[n, j]
        command_sq += X2D[n, j] * X2D[n, j]
        reached_sq += reached * reached
        speed_sq += V[n, j] * V[n, j]
        cross += V[n, j] * reached
    if rate - (RATE_SHARED if shared else 0) == RATE_PAPER:
        v_rate = k_v / dt * (cross - speed_sq)
    else:
        v_rate = 0.5 * k_v / dt * (reached_sq - speed_sq)
    if method == METHOD_PASSIVITY or method == METHOD_PASSIVITY_TANK:
        centre_sq = command_sq / (4.0 * k * k)
        radius_sq = centre_sq - v_rate / k
        if method == METHOD_PASSIVITY_TANK:  # the tank widens the ball by E/(k dt)
            radius_sq += E / (k * dt)
        radius = math.sqrt(max(radius_sq, 0.0))
        distance_sq = 0.0
        for j in range(m):
            offset = F_ref[n, j] - X2D[n, j] / (2.0 * k)
            distance_sq += offset * offset
        # 1 inside the ball, else r/d (< 1); also when r and d are both infinite.
        distance = math.sqrt(distance_sq)
        scale = 1.0 if distance <= radius else radius / distance
        power = 0.0
        force_sq = 0.0
        for j in range(m):
            centre = X2D[n, j] / (2.0 * k)
            F[n, j] = centre + (F_ref[n, j] - centre) * scale
            power += X2D[n, j] * F[n, j]
            force_sq += F[n, j] * F[n, j]
        if method == METHOD_PASSIVITY:
            return E
        return min(max(E + dt * (power - v_rate - k * force_sq), 0.0), E_max)
    supply = command_sq / (2.0 * k) - v_rate
    radius = math.sqrt(max(2.0 / k * (E / dt + supply), 0.0))
    norm_sq = 0.0
    for j in range(m):
        norm_sq += F_ref[n, j] * F_ref[n, j]
    norm = math.sqrt(norm_sq)
    scale = 1.0 if norm <= radius else radius / norm
    force_sq = 0.0
    for j in range(m):
        F[n, j] = F_ref[n, j] * scale
        force_sq += F[n, j] * F[n, j]
    # Where the ball is empty (shared autonomy only) F = 0 and the tank keeps the debt.
    floor = min(0.0, E + dt * supply) if shared else 0.0
    return min(max(E + dt * (supply - 0.5 * k * force_sq), floor), E_max)


@njit(cache=True, error_model="numpy", inline="always")
def _sample_code(P, V, X2D, E, n):  # pragma: no cover - compiled
    """Return ``STATUS_OK``, ``STATUS_NONFINITE`` or ``STATUS_OUT_OF_RANGE`` for sample n."""
    # |x| <= MAX_INPUT is false for NaN and infinities too: one test per entry.
    ok = abs(E[n]) <= MAX_INPUT
    for j in range(P.shape[1]):
        ok = ok and abs(P[n, j]) <= MAX_INPUT and abs(V[n, j]) <= MAX_INPUT \
            and abs(X2D[n, j]) <= MAX_INPUT
    if ok:
        return STATUS_OK
    # x*0 is 0 for finite x and NaN otherwise: which of the two faults it is.
    acc = E[n] * 0.0
    for j in range(P.shape[1]):
        acc += P[n, j] * 0.0 + V[n, j] * 0.0 + X2D[n, j] * 0.0
    return STATUS_OUT_OF_RANGE if acc == 0.0 else STATUS_NONFINITE


@njit(cache=True, error_model="numpy", inline="always")
def _finite_result(F, F_ref, E_next, n):  # pragma: no cover - compiled
    acc = E_next[n] * 0.0
    for j in range(F.shape[1]):
        acc += F[n, j] * 0.0 + F_ref[n, j] * 0.0
    return acc == 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _step_range(start, stop, P, V, X2D, E, kinds, vectors, scalars, k0, k1, method, k, k_v,
                dt, E_max, rate, F, F_ref, E_next, status):  # pragma: no cover - compiled
    m = P.shape[1]
    nb = kinds.shape[0]
    A = np.empty((nb, m))
    # The bounds and the QP's scratch in one allocation (a tick allocates no more for it).
    scratch = np.empty(nb + workspace_size(nb, m))
    b = scratch[:nb]
    work = scratch[nb:]
    u_ref = np.empty(m)
    u = np.empty(m)
    not_ok = 0
    for n in range(start, stop):
        code = _sample_code(P, V, X2D, E, n)
        if code != STATUS_OK:
            pass
        elif not _rows(P, V, n, kinds, vectors, scalars, k0, k1, A, b):
            code = STATUS_CENTRE
        else:
            for j in range(m):
                u_ref[j] = (X2D[n, j] - V[n, j]) / dt
            code = STATUS_OK if _filter(u_ref, A, b, u, work) else STATUS_NEEDS_QP
        status[n] = code
        if code != STATUS_OK:
            not_ok += 1
            for j in range(m):
                F[n, j] = 0.0
                F_ref[n, j] = 0.0
            E_next[n] = E[n] if math.isfinite(E[n]) else 0.0
            continue
        for j in range(m):
            F_ref[n, j] = u[j] - u_ref[j]
        E_next[n] = _project(F_ref, X2D, V, n, E[n], method, k, k_v, dt, E_max, rate, F)
        if not _finite_result(F, F_ref, E_next, n):  # an overflow: the safe state instead
            status[n] = STATUS_OUT_OF_RANGE
            not_ok += 1
            for j in range(m):
                F[n, j] = 0.0
                F_ref[n, j] = 0.0
            E_next[n] = E[n]
    return not_ok


@njit(cache=True, error_model="numpy")
def haptic_step(P, V, X2D, E, kinds, vectors, scalars, k0, k1, method, k, k_v, dt,
                E_max, rate, F, F_ref, E_next, status):  # pragma: no cover - compiled
    """One haptic step for ``N`` samples; return the number of samples not OK.

    Inputs ``P, V, X2D (N, m)`` and ``E (N,)``; outputs ``F, F_ref (N, m)``,
    ``E_next (N,)`` and ``status (N,)`` (``STATUS_*``). A non-finite sample, one
    beyond ``MAX_INPUT``, one whose step overflowed or one at a round shape's centre
    gets zero force and keeps its tank energy.
    """
    return _step_range(0, P.shape[0], P, V, X2D, E, kinds, vectors, scalars, k0, k1, method,
                       k, k_v, dt, E_max, rate, F, F_ref, E_next, status)


@njit(cache=True, error_model="numpy", parallel=True)
def haptic_step_parallel(P, V, X2D, E, kinds, vectors, scalars, k0, k1, method, k, k_v, dt,
                         E_max, rate, F, F_ref, E_next, status):  # pragma: no cover
    """:func:`haptic_step` over chunks of samples on all cores (for large batches)."""
    N = P.shape[0]
    chunks = (N + _CHUNK - 1) // _CHUNK
    counts = np.zeros(chunks, dtype=np.int64)
    for c in prange(chunks):
        counts[c] = _step_range(c * _CHUNK, min(N, (c + 1) * _CHUNK), P, V, X2D, E, kinds,
                                vectors, scalars, k0, k1, method, k, k_v, dt, E_max, rate, F,
                                F_ref, E_next, status)
    return counts.sum()


@njit(cache=True, error_model="numpy")
def project_batch(F_ref, X2D, V, E, method, k, k_v, dt, E_max, rate, F,
                  E_next):  # pragma: no cover - compiled
    """Project given reference forces ``F_ref (N, m)``; write ``F`` and ``E_next``.

    Returns the number of samples whose projection overflowed: those are put in the safe
    state (zero ``F`` and ``F_ref``, the tank kept), as in :func:`haptic_step`.
    """
    overflowed = 0
    for n in range(F_ref.shape[0]):
        E_next[n] = _project(F_ref, X2D, V, n, E[n], method, k, k_v, dt, E_max, rate, F)
        if not _finite_result(F, F_ref, E_next, n):
            overflowed += 1
            for j in range(F.shape[1]):
                F[n, j] = 0.0
                F_ref[n, j] = 0.0
            E_next[n] = E[n]
    return overflowed


@njit(cache=True, error_model="numpy")
def filter_one(p, v, reference, is_command, kinds, vectors, scalars, k0, k1,
               dt):  # pragma: no cover - compiled
    """Run the CBF filter of one sample (1-D ``p``, ``v``, ``reference``): ``(out, status)``.

    ``reference`` is the command ``x2d`` (``is_command``: ``out`` is ``F_ref = u_CBF −
    u_ref`` with ``u_ref = (x2d − v)/dt``) or ``u_ref`` itself (``out`` is ``u_CBF``).
    ``status`` is :func:`haptic_step`'s; ``out`` means something only when it is OK.
    """
    m = p.shape[0]
    P = np.ascontiguousarray(p).reshape((1, m))
    V = np.ascontiguousarray(v).reshape((1, m))
    R = np.ascontiguousarray(reference).reshape((1, m))
    out = np.empty(m)
    code = _sample_code(P, V, R, np.zeros(1), 0)
    if code != STATUS_OK:
        return out, code
    nb = kinds.shape[0]
    A = np.empty((nb, m))
    b = np.empty(nb)
    if not _rows(P, V, 0, kinds, vectors, scalars, k0, k1, A, b):
        return out, STATUS_CENTRE
    u_ref = np.empty(m)
    for j in range(m):
        u_ref[j] = (R[0, j] - V[0, j]) / dt if is_command else R[0, j]
    u = np.empty(m)
    if not _filter(u_ref, A, b, u, workspace(nb, m)):
        return out, STATUS_NEEDS_QP
    finite = 0.0
    for j in range(m):
        out[j] = u[j] - u_ref[j] if is_command else u[j]
        finite += out[j] * 0.0
    return out, STATUS_OK if finite == 0.0 else STATUS_OUT_OF_RANGE


@njit(cache=True, error_model="numpy")
def project_one(F_ref, x2d, v, E, method, k, k_v, dt, E_max,
                rate):  # pragma: no cover - compiled
    """:func:`project_batch` of one sample (1-D vectors): ``(F, E_next, finite)``."""
    m = F_ref.shape[0]
    F_ref_ = np.ascontiguousarray(F_ref).reshape((1, m))
    X2D = np.ascontiguousarray(x2d).reshape((1, m))
    V = np.ascontiguousarray(v).reshape((1, m))
    F = np.empty((1, m))
    E_next = np.empty(1)
    E_next[0] = _project(F_ref_, X2D, V, 0, E, method, k, k_v, dt, E_max, rate, F)
    return F[0], E_next[0], _finite_result(F, F_ref_, E_next, 0)


@njit(cache=True, error_model="numpy")
def step_one(p, v, x2d, F_ref, status, state, rows):  # pragma: no cover - compiled
    """:func:`haptic_step` of one sample (1-D vectors); return ``F`` ``(m,)``, or None.

    Few arguments, since each one costs ~0.07 µs to pass: ``state`` is ``(E, k0, k1,
    method, k, k_v, dt, E_max, rate)``, the tank first; ``rows`` is ``(nb, m + 2)``, each
    barrier's ``(kind, vector, scalar)``. ``F_ref (1, m)``, ``status (1,)`` and the tank
    are written in place, unless the step is not OK: then the tank is left as it was,
    and None returned (the caller takes the general path).
    """
    m = p.shape[0]
    P = np.ascontiguousarray(p).reshape((1, m))
    V = np.ascontiguousarray(v).reshape((1, m))
    X2D = np.ascontiguousarray(x2d).reshape((1, m))
    nb = rows.shape[0]
    kinds = np.empty(nb, dtype=np.int64)
    vectors = np.empty((nb, m))
    scalars = np.empty(nb)
    for i in range(nb):
        kinds[i] = int(rows[i, 0])
        for j in range(m):
            vectors[i, j] = rows[i, 1 + j]
        scalars[i] = rows[i, 1 + m]
    F = np.empty((1, m))
    E = state[0:1]
    before = state[0]
    # The tank is the step's input and output: its energy is read before it is written.
    _step_range(0, 1, P, V, X2D, E, kinds, vectors, scalars, state[1], state[2],
                int(state[3]), state[4], state[5], state[6], state[7], int(state[8]), F,
                F_ref, E, status)
    if status[0] != STATUS_OK:
        state[0] = before
        return None
    return F[0]
# fmt: on
