"""Throughput of the batch simulator against the per-scenario loop, same process.

Run with ``make bench``. One force law (L2 k=1 E_max=0.05) on the paper's wall,
random operators (approach/retreat), a 5 s flight: a closed-loop step is one
control period of one loop (the generator step and its 50 servo ticks of hand and
plant at 1 kHz). The per-scenario loop is ``safeteleop.loop.simulation.simulate`` of one
operator. ``γ_h`` is not computed here (``gains=False``; it is a one-off per
population). Writes ``benchmarks/results/batch.json`` and ``.md``.
"""

from __future__ import annotations

import dataclasses
import time

from reporting import arguments, markdown, write
from safeteleop.config.scenario import load_scenario
from safeteleop.loop.batch import simulate_batch
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import DoubleIntegrator
from safeteleop.loop.population import sample_population
from safeteleop.loop.simulation import simulate


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--duration", type=float, default=5.0)
    args = parser.parse_args()
    scenario = load_scenario()
    law = scenario.condition("L2 k=1 E_max=0.05").law
    run = dict(dt=scenario.dt, K=scenario.K, start_position=scenario.start_position,
               gains=False)
    # Warm-up (JIT) and the per-scenario baseline.
    small = sample_population(4, 0, device=scenario.device, duration=args.duration)
    simulate_batch(law, scenario.barriers, small, scenario.device, args.duration, **run)
    device = dataclasses.replace(scenario.device, force_scale=float(small.force_scale[0]))
    start = time.perf_counter()
    loops = 5
    for _ in range(loops):
        simulate(law, scenario.barriers, DoubleIntegrator(2),
                 SimulatedOperator(small.model(0), small.plan(0), device), device,
                 args.duration, dt=scenario.dt, K=scenario.K,
                 start_position=scenario.start_position)
    steps = round(args.duration / scenario.dt)
    single = loops * steps / (time.perf_counter() - start)
    results = {"per-scenario loop (simulate)": {"N": 1, "steps_per_s": single}}
    for size in args.sizes:
        population = sample_population(size, 1, device=scenario.device, duration=args.duration)
        start = time.perf_counter()
        simulate_batch(law, scenario.barriers, population, scenario.device, args.duration,
                       **run)
        elapsed = time.perf_counter() - start
        results[f"batch N={size:,}"] = {"N": size, "wall_s": elapsed,
                                        "steps_per_s": size * steps / elapsed}
    write(args.out, "batch", results, markdown(
        f"Closed-loop steps (one control period of one loop, 50 servo ticks) per second, "
        f"{args.duration:g} s flights:",
        ("simulator", "N", "closed-loop steps/s", "servo ticks/s", "speed-up"),
        (f"| {name} | {row['N']:,} | {row['steps_per_s'] / 1e6:.3g} M | "
         f"{row['steps_per_s'] * 50 / 1e6:.3g} M | {row['steps_per_s'] / single:,.0f}× |"
         for name, row in results.items())))


if __name__ == "__main__":
    main()
