"""Latency and throughput of one full haptic step: reference force + L2 projection + tank.

Run with ``make bench``. Writes ``benchmarks/results/haptic_step.json`` and
``benchmarks/results/haptic_step.md``. Every number is measured in this one
process, baselines included, because the machine is shared and noisy: compare
the ratios, not the absolute times across runs.
"""

from __future__ import annotations

import platform
import time

import numpy as np

import safeteleop as stp
from reporting import arguments, write
from safeteleop.law.cbf.filter import constraint_rows

DT = 0.05
K0, K1 = 1.0, 2.0
K_L2 = 1.0
K_V = DT / (2 * K_L2)
E_MAX = 0.05


def wall_states(rng, n):
    """States of a flight towards the paper's wall: y in [2, 4], approaching."""
    P = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(2.0, 4.0, n)])
    V = np.column_stack([rng.normal(0, 0.3, n), rng.uniform(0.0, 2.0, n)])
    X = V + rng.normal(0, 0.5, (n, 2))
    return P, V, X


def sphere_field():
    """Ten spheres in a 3D corridor the UAV flies through."""
    centres = [(2.0 * i, (-1) ** i * 0.9, 0.2 * (i % 3)) for i in range(10)]
    return [stp.Sphere(c, 0.6) for c in centres]


def field_states(rng, n):
    P = np.column_stack(
        [rng.uniform(0, 18, n), rng.uniform(-0.6, 0.6, n), rng.uniform(-0.3, 0.5, n)]
    )
    V = np.column_stack([rng.uniform(0.5, 2.0, n), rng.normal(0, 0.8, n), rng.normal(0, 0.3, n)])
    X = V + rng.normal(0, 0.5, (n, 3))
    return P, V, X


def plain_numpy_step(p, v, x2d, E, normal, offset):
    """The step as a user would write it with NumPy arrays: one wall, L2 with tank."""
    u_ref = (x2d - v) / DT
    h = normal @ p + offset
    b = -(K0 * h + K1 * normal @ v)
    deficit = b - normal @ u_ref
    u = u_ref + max(deficit, 0.0) / (normal @ normal) * normal
    F_ref = u - u_ref
    v_dot = K_V / DT * v @ (x2d - v)
    supply = x2d @ x2d / (2 * K_L2) - v_dot
    r = np.sqrt(max(2 / K_L2 * (E / DT + supply), 0.0))
    n = np.linalg.norm(F_ref)
    F = F_ref * (r / n if n > r else 1.0)
    E = min(max(E + DT * (supply - K_L2 / 2 * F @ F), 0.0), E_MAX)
    return F, E


def cvxpy_step_factory(m, barriers):
    """The same step by CVXPY: the CBF-QP and the L2 QCQP as parametrised problems."""
    import cvxpy as cp

    nb = len(barriers)
    u = cp.Variable(m)
    A = cp.Parameter((nb, m))
    b = cp.Parameter(nb)
    u_ref = cp.Parameter(m)
    cbf = cp.Problem(cp.Minimize(cp.sum_squares(u - u_ref)), [A @ u >= b])
    F = cp.Variable(m)
    F_ref = cp.Parameter(m)
    r_sq = cp.Parameter(nonneg=True)
    l2 = cp.Problem(cp.Minimize(cp.sum_squares(F - F_ref)), [cp.sum_squares(F) <= r_sq])

    def step(p, v, x2d, E):
        rows = [bar.gradient(p) for bar in barriers]
        A.value = np.array(rows)
        b.value = np.array(
            [
                -(bar.curvature(p, v) + K0 * bar.value(p) + K1 * g @ v)
                for bar, g in zip(barriers, rows, strict=True)
            ]
        )
        u_ref.value = (x2d - v) / DT
        cbf.solve(solver="CLARABEL")
        F_ref.value = u.value - u_ref.value
        supply = x2d @ x2d / (2 * K_L2) - K_V / DT * v @ (x2d - v)
        r_sq.value = max(2 / K_L2 * (E / DT + supply), 0.0)
        l2.solve(solver="CLARABEL")
        E = min(max(E + DT * (supply - K_L2 / 2 * F.value @ F.value), 0.0), E_MAX)
        return F.value, E

    return step


def latencies_us(call, states, repeats):
    """Per-call wall time (µs) of call(p, v, x2d) cycling over states."""
    P, V, X = states
    n = P.shape[0]
    for i in range(min(n, 50)):  # warm-up (JIT, caches)
        call(P[i], V[i], X[i])
    times = np.empty(repeats)
    clock = time.perf_counter_ns
    for i in range(repeats):
        j = i % n
        start = clock()
        call(P[j], V[j], X[j])
        times[i] = clock() - start
    return times / 1e3


def summary(times):
    return {
        "p50_us": float(np.percentile(times, 50)),
        "p99_us": float(np.percentile(times, 99)),
        "mean_us": float(np.mean(times)),
        "calls": int(times.size),
    }


def throughput(call, states, repeats=7):
    """Samples per second of a batch call (best of ``repeats`` after a warm-up)."""
    call(*states)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        call(*states)
        best = min(best, time.perf_counter() - start)
    return states[0].shape[0] / best


def run(repeats: int, batch: int) -> dict:
    rng = np.random.default_rng(0)
    wall = stp.HalfSpace((0.0, -1.0), 4.0)
    results: dict = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }

    states = wall_states(rng, 1000)
    generator = stp.L2GainGenerator(wall, DT, k=K_L2, E_max=E_MAX)
    numpy_generator = stp.L2GainGenerator(wall, DT, k=K_L2, E_max=E_MAX, backend="numpy")
    tank = [0.0]

    def plain(p, v, x2d):
        _, tank[0] = plain_numpy_step(p, v, x2d, tank[0], wall.normal, wall.offset)

    public_tank = [0.0]

    def public(p, v, x2d):  # the public functions on one sample, arguments checked
        F_ref = stp.reference_force(p, v, x2d, wall, DT, (K0, K1))
        _, public_tank[0] = stp.l2_projection(F_ref, x2d, v, public_tank[0], K_L2, K_V, DT, E_MAX)

    cvx = cvxpy_step_factory(2, [wall])
    cvx_tank = [0.0]

    def cvxpy_call(p, v, x2d):
        _, cvx_tank[0] = cvx(p, v, x2d, cvx_tank[0])

    one_wall = {
        "safeteleop (numba)": summary(latencies_us(generator.step, states, repeats)),
        "safeteleop (numpy backend)": summary(
            latencies_us(numpy_generator.step, states, repeats // 4)
        ),
        "plain NumPy": summary(latencies_us(plain, states, repeats)),
        "public functions (reference_force + l2_projection)": summary(
            latencies_us(public, states, repeats // 4)
        ),
        "CVXPY (Clarabel)": summary(latencies_us(cvxpy_call, states, max(200, repeats // 100))),
    }
    results["one_wall"] = one_wall

    spheres = sphere_field()
    field = field_states(rng, 1000)
    field_generator = stp.L2GainGenerator(spheres, DT, k=K_L2, E_max=E_MAX)
    needs_qp = np.zeros(1000, dtype=bool)
    for i in range(1000):  # count the states that need the QP solver (≥ 2 active rows)
        A, b = constraint_rows(field[0][i], field[1][i], spheres, K0, K1)
        u_ref = (field[2][i] - field[1][i]) / DT
        slack = A @ u_ref - b
        needs_qp[i] = np.count_nonzero(slack < 0) >= 2
    cvx_field = cvxpy_step_factory(3, spheres)
    cvx_field_tank = [0.0]

    def cvxpy_field_call(p, v, x2d):
        _, cvx_field_tank[0] = cvx_field(p, v, x2d, cvx_field_tank[0])

    results["ten_spheres"] = {
        "safeteleop (numba)": summary(latencies_us(field_generator.step, field, repeats)),
        "CVXPY (Clarabel)": summary(
            latencies_us(cvxpy_field_call, field, max(200, repeats // 100))
        ),
        "states with >= 2 violated rows at u_ref": float(needs_qp.mean()),
    }

    big = wall_states(rng, batch)
    batch_generator = stp.L2GainGenerator(wall, DT, k=K_L2, E_max=E_MAX)
    batch_numpy = stp.L2GainGenerator(wall, DT, k=K_L2, E_max=E_MAX, backend="numpy")

    empty_tank = np.zeros(batch)

    def public_kernels(P, V, X, E=empty_tank):
        F_ref = stp.reference_force(P, V, X, wall, DT)
        return stp.l2_projection(F_ref, X, V, E, K_L2, K_V, DT, E_MAX)

    results["batch"] = {
        "N": batch,
        "safeteleop (numba) samples/s": throughput(batch_generator.step, big),
        "safeteleop (numpy backend) samples/s": throughput(batch_numpy.step, big),
        "public kernels (validated NumPy) samples/s": throughput(public_kernels, big),
    }
    return results


def markdown(results: dict) -> str:
    lines = [
        "| case | implementation | p50 (µs) | p99 (µs) | vs safeteleop p50 |",
        "|---|---|---:|---:|---:|",
    ]
    for case in ("one_wall", "ten_spheres"):
        rows = {k: v for k, v in results[case].items() if isinstance(v, dict)}
        ours = rows["safeteleop (numba)"]["p50_us"]
        for name, row in rows.items():
            lines.append(
                f"| {case.replace('_', ' ')} | {name} | {row['p50_us']:.1f} | "
                f"{row['p99_us']:.1f} | {row['p50_us'] / ours:.1f}× |"
            )
    batch = results["batch"]
    lines += [
        "",
        f"Batch of N = {batch['N']:,} samples (one wall):",
        "",
        "| implementation | samples/s |",
        "|---|---:|",
    ]
    for name, value in batch.items():
        if name != "N":
            lines.append(f"| {name.removesuffix(' samples/s')} | {value / 1e6:.1f} M |")
    share = results["ten_spheres"]["states with >= 2 violated rows at u_ref"]
    lines += [
        "",
        f"Ten spheres: {share:.0%} of the sampled states have two or more violated "
        "rows at u_ref (the QP-solver path is taken when no single projection is "
        "feasible).",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--repeats", type=int, default=20000)
    parser.add_argument("--batch", type=int, default=100_000)
    args = parser.parse_args()
    results = run(args.repeats, args.batch)
    write(args.out, "haptic_step", results, markdown(results))


if __name__ == "__main__":
    main()
