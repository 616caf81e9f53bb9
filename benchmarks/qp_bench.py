"""The multi-obstacle CBF-QP: the worst tick and a batch, against free space, at N = 100.

Run with ``make bench``. Writes ``benchmarks/results/qp.json`` and ``qp.md``.

The scene is a floor and 99 spheres: one sphere just above the floor where the UAV
flies, 98 farther off. *QP states* are states near the floor and that sphere, moving
into both, whose CBF-QP no single projection solves (two active rows: the QP path);
*free states* are states of the same scene clear of every row. One generator (L2,
``k = 1``, ``E_max = 0.05``) steps both, one sample a tick and as batches of 20,000; the
ratios compare the two in this one process. ``--baseline REV`` runs the same
measurement on another revision in a fresh process, alternately with this checkout (the
before and after of a change); absolute times across processes are only indicative on
a shared machine.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DT = 0.05
K = (1.0, 2.0)
N_OBSTACLES = 100
BATCH = 20_000


def scene():
    """A floor (z >= 0) and 99 spheres: one just above the floor at the origin."""
    import safeteleop as stp

    rng = np.random.default_rng(7)
    barriers = [stp.HalfSpace((0.0, 0.0, 1.0), 0.0), stp.Sphere((0.0, 0.0, 1.1), 0.5)]
    for _ in range(N_OBSTACLES - 2):
        centre = (rng.uniform(6, 40), rng.uniform(-20, 20), rng.uniform(1, 10))
        barriers.append(stp.Sphere(centre, rng.uniform(0.3, 1.0)))
    return barriers


def needs_qp(barriers, p, v, x2d):
    """Whether no single projection of ``u_ref`` meets every row (the QP path)."""
    from safeteleop.law.cbf.filter import constraint_rows

    A, b = constraint_rows(p, v, barriers, *K)
    u_ref = (x2d - v) / DT

    def meets(u):
        return bool(np.all(A @ u - b >= -1e-10 * (1 + np.abs(b))))

    if meets(u_ref):
        return False
    for i in range(len(b)):
        deficit = b[i] - A[i] @ u_ref
        if deficit > 0 and meets(u_ref + deficit / (A[i] @ A[i]) * A[i]):
            return False
    return True


def states(barriers, rng, n, qp):
    """``n`` QP states (``qp``) or free states of the scene, as ``(P, V, X2D)``."""
    found = []
    while len(found) < n:
        if qp:  # under the sphere, near the floor, moving down and in
            p = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.1, 0.4)])
            v = np.array([-0.8 * p[0], -0.8 * p[1], rng.uniform(-1.0, 0.2)])
            x2d = v + np.array([-p[0], -p[1], 0.0]) + rng.normal(0, 0.3, 3) - [0, 0, 0.5]
            if needs_qp(barriers, p, v, x2d):
                found.append((p, v, x2d))
        else:  # open air above the floor, far from the spheres, slow
            p = np.array([rng.uniform(-4, -2), rng.uniform(-4, 4), rng.uniform(3, 6)])
            v = rng.normal(0, 0.2, 3)
            found.append((p, v, v + rng.normal(0, 0.2, 3)))
    return tuple(np.array(column) for column in zip(*found, strict=True))


def tick_latencies_us(generator, P, V, X, ticks):
    """Times of ``ticks`` single-sample steps over the states in turn, µs."""
    times = np.empty(ticks)
    n = P.shape[0]
    for i in range(ticks):
        j = i % n
        p, v, x = P[j], V[j], X[j]
        start = time.perf_counter()
        generator.step(p, v, x)
        times[i] = time.perf_counter() - start
    return times * 1e6


def measure(ticks: int, rounds: int) -> dict:
    """The measurement of the module docstring, in this process."""
    import safeteleop as stp

    barriers = scene()
    rng = np.random.default_rng(0)
    qp_states = states(barriers, rng, 1000, True)
    free_states = states(barriers, rng, 1000, False)
    generator = stp.L2GainGenerator(barriers, DT, K=K, k=1.0, E_max=0.05)
    for S in (qp_states, free_states):  # compiled, warm
        tick_latencies_us(generator, *S, 2000)
    free, qp = [], []
    for _ in range(rounds):  # alternating blocks: the machine's load falls on both alike
        free.append(tick_latencies_us(generator, *free_states, ticks // rounds))
        qp.append(tick_latencies_us(generator, *qp_states, ticks // rounds))
    free_t, qp_t = np.concatenate(free), np.concatenate(qp)
    batch_qp = tuple(np.tile(a, (BATCH // 1000, 1)) for a in qp_states)
    batch_free = tuple(np.tile(a, (BATCH // 1000, 1)) for a in free_states)
    batch = stp.L2GainGenerator(barriers, DT, K=K, k=1.0, E_max=0.05)
    for S in (batch_qp, batch_free):
        batch.step(*S)
    rates = {"free": [], "qp": []}
    for _ in range(rounds):
        for name, S in (("free", batch_free), ("qp", batch_qp)):
            start = time.perf_counter()
            batch.step(*S)
            rates[name].append(BATCH / (time.perf_counter() - start))
    result = {
        "N_obstacles": len(barriers),
        "tick_free_p50_us": float(np.percentile(free_t, 50)),
        "tick_free_p99_us": float(np.percentile(free_t, 99)),
        "tick_qp_p50_us": float(np.percentile(qp_t, 50)),
        "tick_qp_p99_us": float(np.percentile(qp_t, 99)),
        "batch": BATCH,
        "batch_free_samples_per_s": statistics.median(rates["free"]),
        "batch_qp_samples_per_s": statistics.median(rates["qp"]),
    }
    result["worst_tick_ratio"] = result["tick_qp_p99_us"] / result["tick_free_p50_us"]
    result["batch_qp_share"] = result["batch_qp_samples_per_s"] / result["batch_free_samples_per_s"]
    return result


def in_child(source: Path, ticks: int, rounds: int) -> dict:
    """:func:`measure` in a fresh Python whose ``safeteleop`` is the one in ``source``."""
    env = {**os.environ, "PYTHONPATH": f"{source}{os.pathsep}{Path(__file__).parent}"}
    command = [sys.executable, __file__, "--child", "--ticks", str(ticks), "--rounds", str(rounds)]
    out = subprocess.run(
        command, env=env, check=True, capture_output=True, text=True, cwd=source.parent
    ).stdout
    return json.loads(out.splitlines()[-1])


def table(ours: dict, before: dict | None, revision: str | None) -> str:
    from reporting import markdown

    rows = []
    names = (
        ("tick_free_p50_us", "tick, free space, p50 (µs)", "{:.1f}"),
        ("tick_qp_p50_us", "tick, two active rows (QP), p50 (µs)", "{:.1f}"),
        ("tick_qp_p99_us", "tick, two active rows (QP), p99 (µs)", "{:.1f}"),
        ("worst_tick_ratio", "QP tick p99 / free tick p50", "{:.2f}×"),
        ("batch_free_samples_per_s", f"batch of {BATCH:,}, free space (samples/s)", "{:,.0f}"),
        ("batch_qp_samples_per_s", f"batch of {BATCH:,}, QP states (samples/s)", "{:,.0f}"),
        ("batch_qp_share", "batch QP / free throughput", "{:.0%}"),
    )
    for key, label, fmt in names:
        cells = [fmt.format(ours[key])]
        if before is not None:
            cells.append(fmt.format(before[key]))
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    header = ["N = 100 obstacles (a floor and 99 spheres)", "this checkout"]
    if before is not None:
        header.append(f"`{revision}`")
    return markdown("Multi-obstacle CBF-QP (L2, k = 1, E_max = 0.05)", header, rows)


def main() -> None:
    from reporting import arguments, exported, write

    parser = arguments(__doc__)
    parser.add_argument("--ticks", type=int, default=40_000)
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--baseline", metavar="REV", help="a git revision to measure too")
    parser.add_argument("--child", action="store_true", help=argparse_hidden())
    args = parser.parse_args()
    if args.child:
        import safeteleop

        print(json.dumps({**measure(args.ticks, args.rounds), "source": safeteleop.__file__}))
        return
    ours = measure(args.ticks, args.rounds)
    before = None
    if args.baseline:
        with tempfile.TemporaryDirectory() as folder:
            before = in_child(exported(args.baseline, Path(folder)), args.ticks, args.rounds)
    results = {"this": ours, "baseline": before, "baseline_revision": args.baseline}
    write(args.out, "qp", results, table(ours, before, args.baseline))


def argparse_hidden() -> str:
    """The help of an option for the benchmark's own use."""
    import argparse

    return argparse.SUPPRESS


if __name__ == "__main__":
    main()
