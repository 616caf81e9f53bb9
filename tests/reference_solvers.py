"""Independent solutions of the method's convex programs with a general solver (CVXPY).

These restate each problem in the form the paper writes it, not the closed form
the package implements, and solve it with general solvers: OSQP (ADMM with
polishing) for the QPs, Clarabel (interior point) for the quadratically
constrained ones.
"""

import cvxpy as cp
import numpy as np
from scipy import optimize

SOLVER = "CLARABEL"


class InaccurateReference(Exception):
    """The reference solver could not solve this (ill-conditioned) instance accurately."""


def _solve_qp(problem):
    """Solve a QP with OSQP (ADMM, then active-set polishing: exact on degenerate optima)."""
    problem.solve(
        solver="OSQP",
        eps_abs=1e-11,
        eps_rel=1e-11,
        eps_prim_inf=1e-9,
        eps_dual_inf=1e-9,
        polishing=True,
        max_iter=200000,
    )


def _solve(problem):
    """Solve as tightly as the interior-point method allows on this (maybe degenerate) problem."""
    for tol in (1e-11, 1e-10, 1e-9, 1e-8):
        try:
            problem.solve(
                solver=SOLVER, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, max_iter=500
            )
        except cp.SolverError:
            continue
        if problem.status in ("optimal", "infeasible"):
            return
    problem.solve(solver=SOLVER)


def cbf_qp(p, v, u_ref, barriers, K):
    """Paper eq. (CBF-QP) from the barrier derivatives, or None if infeasible."""
    u = cp.Variable(p.shape[0])
    constraints = []
    for barrier in barriers:
        grad = barrier.gradient(p)
        hess = barrier.hessian(p)
        constraints.append(grad @ u + v @ hess @ v + K[0] * barrier.value(p) + K[1] * grad @ v >= 0)
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(u - u_ref)), constraints)
    _solve_qp(problem)
    if problem.status == "optimal_inaccurate":
        raise InaccurateReference(problem.status)
    if problem.status != "optimal":
        return None
    return u.value


def least_violation(p, v, u_ref, barriers, K):
    """Lexicographic least violation: min ‖s‖², then min ‖u − u_ref‖² at that violation."""
    m = p.shape[0]
    A = np.stack([b.gradient(p) for b in barriers])
    rhs = np.array(
        [-(v @ b.hessian(p) @ v + K[0] * b.value(p) + K[1] * b.gradient(p) @ v) for b in barriers]
    )
    u = cp.Variable(m)
    s = cp.Variable(len(barriers))
    phase1 = cp.Problem(cp.Minimize(cp.sum_squares(s)), [A @ u + s >= rhs, s >= 0])
    _solve_qp(phase1)
    best = phase1.value
    violation = np.maximum(rhs - A @ u.value, 0.0)
    u2 = cp.Variable(m)
    phase2 = cp.Problem(cp.Minimize(cp.sum_squares(u2 - u_ref)), [A @ u2 >= rhs - violation - 1e-9])
    _solve_qp(phase2)
    return u2.value, best


def _polish(F_ref, constraint, start, scale):
    """Refine an interior-point solution with SLSQP (an active-set SQP method).

    Interior-point solutions sit ~sqrt(tolerance) inside a weakly active constraint;
    SLSQP from there lands on the boundary to machine precision.
    """
    result = optimize.minimize(
        lambda F: 0.5 * np.sum((F - F_ref) ** 2),
        start,
        jac=lambda F: F - F_ref,
        constraints=[{"type": "ineq", "fun": constraint}],
        method="SLSQP",
        options={"ftol": 1e-16, "maxiter": 500},
    )
    return result.x if constraint(result.x) >= -1e-10 * scale(result.x) else start


def passivity(F_ref, x2d, v, k, k_v, dt):
    """Paper eq. (Passivity): min ½‖F − F_ref‖² s.t. x2dᵀF ≥ V̇ + k FᵀF."""
    F = cp.Variable(F_ref.shape[0])
    v_dot = k_v / dt * v @ (x2d - v)
    problem = cp.Problem(
        cp.Minimize(0.5 * cp.sum_squares(F - F_ref)), [x2d @ F >= v_dot + k * cp.sum_squares(F)]
    )
    _solve(problem)
    return _polish(
        F_ref,
        lambda G: x2d @ G - v_dot - k * G @ G,
        F.value,
        lambda G: 1 + abs(x2d @ G) + abs(v_dot) + k * G @ G,
    )


def l2_tank(F_ref, x2d, v, E, k, k_v, dt, v_rate):
    """Paper eq. (optimal F with tank): min over (F, ε) with the tank's equality and bound."""
    F = cp.Variable(F_ref.shape[0])
    eps = cp.Variable()
    supply = x2d @ x2d / (2 * k) - v_rate
    problem = cp.Problem(
        cp.Minimize(0.5 * cp.sum_squares(F - F_ref)),
        # The equality k/2‖F‖² + ε = supply, relaxed to ≤ (tight at the optimum, convex).
        [k / 2 * cp.sum_squares(F) + eps <= supply, eps >= -E / dt],
    )
    _solve(problem)
    return _polish(
        F_ref,
        lambda G: supply + E / dt - k / 2 * G @ G,
        F.value,
        lambda G: 1 + abs(supply) + E / dt + k / 2 * G @ G,
    )
