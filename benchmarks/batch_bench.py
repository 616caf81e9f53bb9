"""Throughput of the batch simulator against the per-scenario loop, same process.

Run with ``make bench``. One force law (L2 k=1 E_max=0.05) on the paper's wall,
random operators (approach/retreat), a 5 s flight: a closed-loop step is one
control period of one loop (the generator step and its 50 servo ticks of hand,
device output stage and plant at 1 kHz). The per-scenario loop is
``safeteleop.loop.simulation.simulate`` of one operator. ``γ_h`` is not computed here
(``gains=False``; it is a one-off per population).

Two yardsticks beside it, at N = 100,000:

- **the least physics a tick needs**: one compiled kernel of just the hand's
  mass-spring-damper (exact ZOH), the device map (gain, no dead zone, no clip) and
  the double integrator, with the force held at zero and no law, station, output
  stage, delay or plan; a bound on what any batch simulator of this loop can reach;
- **another revision** (``--baseline REV``, e.g. the main before a change): its
  ``src`` is exported with ``git archive`` and the same batch is flown by it and by
  this checkout in fresh processes, alternately (``--rounds``), so that the ratio
  is measured side by side on the same machine, not against a number.

Writes ``benchmarks/results/batch.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit, prange

from reporting import REPO, arguments, exported, markdown, write
from safeteleop.config.scenario import load_scenario
from safeteleop.loop.batch.simulator import simulate_batch
from safeteleop.loop.operator import SimulatedOperator, hand_transitions
from safeteleop.loop.plants import DoubleIntegrator
from safeteleop.loop.population import sample_population
from safeteleop.loop.simulation import simulate

#: Loops per chunk of the least-physics kernel (loops inside, vectorised).
CHUNK = 256


@njit(error_model="numpy", parallel=True)
def least_physics(steps, ticks, h, dt, gain, P, V, D, Ddot, plan, stiffness, phi, gamma):
    """Fly ``N`` loops of hand, device map and double integrator ``steps`` periods."""
    N, m = P.shape
    for c in prange((N + CHUNK - 1) // CHUNK):
        start = c * CHUNK
        size = min(N, start + CHUNK) - start
        p = np.empty(size)
        v = np.empty(size)
        u = np.empty(size)
        d = np.empty(size)
        rate = np.empty(size)
        f00, f01, f10, f11 = (
            phi[start : start + size, 0, 0].copy(),
            phi[start : start + size, 0, 1].copy(),
            phi[start : start + size, 1, 0].copy(),
            phi[start : start + size, 1, 1].copy(),
        )
        g0, g1 = gamma[start : start + size, 0].copy(), gamma[start : start + size, 1].copy()
        drive = np.empty(size)
        for a in range(m):
            for i in range(size):
                drive[i] = stiffness[start + i] * plan[start + i, a]
                p[i] = P[start + i, a]
                v[i] = V[start + i, a]
                d[i] = D[start + i, a]
                rate[i] = Ddot[start + i, a]
            for _ in range(steps):
                for i in range(size):  # the device map and u_ref, once a period
                    u[i] = (gain * d[i] - v[i]) / dt
                for _ in range(ticks):
                    for i in range(size):
                        d_next = f00[i] * d[i] + f01[i] * rate[i] + g0[i] * drive[i]
                        rate[i] = f10[i] * d[i] + f11[i] * rate[i] + g1[i] * drive[i]
                        d[i] = d_next
                        p[i] += v[i] * h + 0.5 * u[i] * h * h
                        v[i] += u[i] * h
            for i in range(size):
                P[start + i, a] = p[i]
                V[start + i, a] = v[i]
                D[start + i, a] = d[i]
                Ddot[start + i, a] = rate[i]


def fly_batch(size: int, duration: float) -> float:
    """Fly the benchmark's batch of ``size`` loops once (after a warm-up); wall time, s."""
    scenario = load_scenario()
    law = scenario.condition("L2 k=1 E_max=0.05").law
    run = dict(dt=scenario.dt, K=scenario.K, start_position=scenario.start_position, gains=False)
    for warm in (4, 10_000):  # compile the serial and the parallel kernels first
        small = sample_population(warm, 0, device=scenario.device, duration=duration)
        simulate_batch(law, scenario.barriers, small, scenario.device, 0.5, **run)
    population = sample_population(size, 1, device=scenario.device, duration=duration)
    start = time.perf_counter()
    simulate_batch(law, scenario.barriers, population, scenario.device, duration, **run)
    return time.perf_counter() - start


def fly_least_physics(size: int, duration: float) -> float:
    """The least-physics kernel on the benchmark's population; wall time, s."""
    scenario = load_scenario()
    device = scenario.device
    population = sample_population(size, 1, device=device, duration=duration)
    phi, gamma = hand_transitions(
        population.mass_kg,
        population.damping_ns_per_m,
        population.stiffness_n_per_m,
        device.servo_period,
    )
    ticks = device.ticks_per(scenario.dt)
    steps = round(duration / scenario.dt)
    m = population.dim

    def state() -> list[np.ndarray]:
        return [
            np.tile(np.asarray(scenario.start_position, dtype=float), (size, 1)),
            np.zeros((size, m)),
            population.plan_displacement_m[:, 0, :].copy(),
            np.zeros((size, m)),
        ]

    plan = np.ascontiguousarray(population.plan_displacement_m[:, -1, :])
    args = (device.servo_period, scenario.dt, float(device.velocity_gain))
    least_physics(1, ticks, *args, *state(), plan, population.stiffness_n_per_m, phi, gamma)
    arrays = state()
    start = time.perf_counter()
    least_physics(steps, ticks, *args, *arrays, plan, population.stiffness_n_per_m, phi, gamma)
    return time.perf_counter() - start


def in_child(source: Path, size: int, duration: float) -> float:
    """:func:`fly_batch` in a fresh Python whose ``safeteleop`` is the one in ``source``."""
    env = {**os.environ, "PYTHONPATH": str(source)}
    command = [sys.executable, __file__, "--child", str(size), "--duration", str(duration)]
    out = subprocess.run(
        command, env=env, check=True, capture_output=True, text=True, cwd=source.parent
    ).stdout
    report = json.loads(out.splitlines()[-1])
    if not Path(report["source"]).is_relative_to(source):
        raise RuntimeError(f"the child flew {report['source']}, not the code in {source}")
    return float(report["wall_s"])


def side_by_side(revision: str, size: int, duration: float, rounds: int) -> dict:
    """Median wall times of this checkout and of ``revision``, flown alternately."""
    with tempfile.TemporaryDirectory() as folder:
        baseline = exported(revision, Path(folder))
        ours: list[float] = []
        theirs: list[float] = []
        for _ in range(rounds):
            ours.append(in_child(REPO / "src", size, duration))
            theirs.append(in_child(baseline, size, duration))
    return {
        "revision": revision,
        "N": size,
        "rounds": rounds,
        "wall_s": ours,
        "baseline_wall_s": theirs,
        "speed_up": statistics.median(theirs) / statistics.median(ours),
    }


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument(
        "--baseline", metavar="REV", help="a git revision to fly side by side at N = 100,000"
    )
    parser.add_argument(
        "--rounds", type=int, default=3, help="alternating runs of each side (default 3)"
    )
    parser.add_argument("--child", type=int, metavar="N", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        import safeteleop

        print(
            json.dumps(
                {"wall_s": fly_batch(args.child, args.duration), "source": safeteleop.__file__}
            )
        )
        return
    scenario = load_scenario()
    law = scenario.condition("L2 k=1 E_max=0.05").law
    small = sample_population(4, 0, device=scenario.device, duration=args.duration)
    device = dataclasses.replace(scenario.device, force_scale=float(small.force_scale[0]))
    simulate(
        law,
        scenario.barriers,
        DoubleIntegrator(2),  # warm-up (JIT)
        SimulatedOperator(small.model(0), small.plan(0), device),
        device,
        1.0,
        dt=scenario.dt,
        K=scenario.K,
        start_position=scenario.start_position,
    )
    start = time.perf_counter()
    loops = 5
    for _ in range(loops):
        simulate(
            law,
            scenario.barriers,
            DoubleIntegrator(2),
            SimulatedOperator(small.model(0), small.plan(0), device),
            device,
            args.duration,
            dt=scenario.dt,
            K=scenario.K,
            start_position=scenario.start_position,
        )
    steps = round(args.duration / scenario.dt)
    single = loops * steps / (time.perf_counter() - start)
    results: dict = {"per-scenario loop (simulate)": {"N": 1, "steps_per_s": single}}
    for size in args.sizes:
        elapsed = fly_batch(size, args.duration)
        results[f"batch N={size:,}"] = {
            "N": size,
            "wall_s": elapsed,
            "steps_per_s": size * steps / elapsed,
        }
    yardstick = 100_000
    elapsed = fly_least_physics(yardstick, args.duration)
    results["least physics (hand, device map, integrator) N=100,000"] = {
        "N": yardstick,
        "wall_s": elapsed,
        "steps_per_s": yardstick * steps / elapsed,
    }
    batch = results.get(f"batch N={yardstick:,}")
    lines = [
        f"| {name} | {row['N']:,} | {row['steps_per_s'] / 1e6:.3g} M | "
        f"{row['steps_per_s'] * 50 / 1e6:.3g} M | {row['steps_per_s'] / single:,.0f}× |"
        for name, row in results.items()
    ]
    notes = []
    if batch:
        share = (
            batch["steps_per_s"]
            / results["least physics (hand, device map, integrator) N=100,000"]["steps_per_s"]
        )
        notes.append(
            f"The batch at N = 100,000 runs at {share:.0%} of the least-physics kernel's rate."
        )
    if args.baseline:
        compared = side_by_side(args.baseline, yardstick, args.duration, args.rounds)
        results["side by side"] = compared
        ours, theirs = (statistics.median(compared[key]) for key in ("wall_s", "baseline_wall_s"))
        notes.append(
            f"Side by side with `{args.baseline}` ({args.rounds} alternating fresh processes "
            f"each, N = 100,000, median): {yardstick * steps / theirs / 1e6:.3g} M → "
            f"{yardstick * steps / ours / 1e6:.3g} M closed-loop steps/s, "
            f"{compared['speed_up']:.2f}× faster."
        )
    table = markdown(
        f"Closed-loop steps (one control period of one loop, 50 servo ticks) per second, "
        f"{args.duration:g} s flights:",
        ("simulator", "N", "closed-loop steps/s", "servo ticks/s", "speed-up"),
        lines,
    )
    write(args.out, "batch", results, table + ("\n" + "\n\n".join(notes) + "\n" if notes else ""))


if __name__ == "__main__":
    main()
