"""The ``safeteleop`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from safeteleop.barriers import HalfSpace
from safeteleop.generators import create_generator

PAPER_DT = 0.05
PAPER_WALL = HalfSpace((0.0, -1.0), 4.0)

#: The paper's five conditions (§IV) plus the sampled-rate variant of each L2 one.
DEMO_CONDITIONS: list[tuple[str, str, dict[str, float | str]]] = [
    ("raw CBF", "raw", {}),
    ("passivity k=1", "passivity", {"k": 1.0}),
    ("L2 k=1 E_max=0", "l2", {"k": 1.0, "E_max": 0.0}),
    ("L2 k=1 E_max=0.05", "l2", {"k": 1.0, "E_max": 0.05}),
    ("L2 k=0.5 E_max=0", "l2", {"k": 0.5, "E_max": 0.0}),
    ("L2 k=1 E_max=0.05 sampled", "l2", {"k": 1.0, "E_max": 0.05, "energy_rate": "sampled"}),
]


def demo_commands(dt: float) -> np.ndarray:
    """Commanded velocity (m/s) along y: approach, retreat, hold, fast approach."""
    t = np.arange(0.0, 9.0, dt)
    y = np.select(
        [t < 2.5, t < 4.0, t < 5.5, t < 6.5],
        [1.2, -1.0, 0.0, 2.0],
        default=0.0,
    )
    return np.column_stack([np.zeros_like(t), y])


def run_demo() -> int:
    """Fly the paper's wall with a scripted command in the deadbeat loop and print a table."""
    commands = demo_commands(PAPER_DT)
    print("The paper's wall (h = 4 - y), dt = 0.05 s, k_v = dt/(2k); scripted command, "
          "double integrator driven by u_ref.\n")
    header = f"{'condition':28s} {'max|F|':>8s} {'∫|F|²dt':>9s} {'L2 bound':>9s} " \
             f"{'margin':>8s} {'min h':>7s}"
    print(header)
    print("-" * len(header))
    for label, method, options in DEMO_CONDITIONS:
        generator = create_generator(method, PAPER_WALL, PAPER_DT, **options)
        p = np.zeros(2)
        v = np.zeros(2)
        forces = []
        heights = []
        for x2d in commands:
            forces.append(generator.step(p, v, x2d))
            heights.append(float(PAPER_WALL.value(p)))
            p, v = p + PAPER_DT * (v + x2d) / 2.0, x2d.copy()
        F = np.array(forces)
        k = float(options.get("k", 1.0))
        energy = float(np.sum(F**2) * PAPER_DT)
        bound = float(np.sum(commands**2) * PAPER_DT / k**2)
        print(f"{label:28s} {np.max(np.linalg.norm(F, axis=1)):8.3f} {energy:9.3f} "
              f"{bound:9.3f} {bound - energy:8.3f} {min(heights):7.3f}")
    print("\nThe raw force carries no bound; the projections keep ∫|F|²dt under "
          "(1/k²)∫|x2d|²dt + (2/k)(V(0) + E(0)).")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status.

    """
    parser = argparse.ArgumentParser(
        prog="safeteleop",
        description="Safe and stable haptic teleoperation of UAVs (CBF + finite L2 gain).",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("demo", help="fly the paper's wall with every force law (kernels only)")
    args = parser.parse_args(argv)
    if args.command == "demo":
        return run_demo()
    return 2  # pragma: no cover - argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
