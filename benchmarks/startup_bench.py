"""Start-up: how long a command takes from the keystroke, against ``import numpy``.

Each case is a fresh Python process, timed whole (start to exit). The cases run in
interleaved rounds (every case once per round, in a shuffled order), so that the load of
this shared machine falls on all of them alike, and each is reported as p50/p99 over the
rounds and as a ratio of its p50 to the p50 of ``python -c "import numpy"`` measured in
the same rounds:

- ``safeteleop --help``, and two subcommands' help (each builds only its own flags);
- ``import safeteleop``, which must load no Numba, SciPy or MuJoCo (checked);
- the first generator tick: ``import safeteleop``, an ``L2GainGenerator`` and one
  ``step`` (Numba's on-disk cache warm, as ``make demo`` leaves it).

With ``--baseline REV`` the help and the first tick are also timed for another revision's
``src`` (exported with ``git archive``), in the same rounds.
"""

from __future__ import annotations

import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from reporting import REPO, arguments, exported, markdown, write

FIRST_TICK = (
    "import numpy as np, safeteleop as stp; "
    "g = stp.L2GainGenerator([stp.HalfSpace((0.0, -1.0), 4.0)], 0.05, k=1.0, E_max=0.05); "
    "g.step(np.array([0.0, 3.0]), np.array([0.0, 1.0]), np.array([0.0, 1.0]))"
)
HEAVY = (
    "import sys, safeteleop; "
    "print(sorted(m for m in ('numba', 'scipy', 'mujoco') if m in sys.modules))"
)


def cases(source: Path) -> dict[str, list[str]]:
    """The commands timed against the ``safeteleop`` in ``source``."""
    cli = [
        sys.executable,
        "-c",
        "import sys; from safeteleop.apps.cli import run; sys.argv[0] = 'safeteleop'; run()",
    ]
    return {
        "safeteleop --help": [*cli, "--help"],
        "safeteleop study --help": [*cli, "study", "--help"],
        "safeteleop fly --help": [*cli, "fly", "--help"],
        "import safeteleop": [sys.executable, "-c", "import safeteleop"],
        "first generator tick": [sys.executable, "-c", FIRST_TICK],
    }


def timed(command: list[str], source: Path) -> float:
    """Wall time of one fresh process, s."""
    env = {**os.environ, "PYTHONPATH": str(source)}
    start = time.perf_counter()
    subprocess.run(command, env=env, check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = arguments(__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--baseline", metavar="REV", help="a git revision timed side by side")
    args = parser.parse_args()
    ours = REPO / "src"
    heavy = subprocess.run(
        [sys.executable, "-c", HEAVY],
        env={**os.environ, "PYTHONPATH": str(ours)},
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    with tempfile.TemporaryDirectory() as folder:
        runs: dict[str, tuple[list[str], Path]] = {
            "import numpy": ([sys.executable, "-c", "import numpy"], ours)
        }
        runs.update({name: (command, ours) for name, command in cases(ours).items()})
        if args.baseline:
            theirs = exported(args.baseline, Path(folder))
            for name in ("safeteleop --help", "first generator tick"):
                runs[f"{name} ({args.baseline})"] = (cases(theirs)[name], theirs)
        for command, source in runs.values():  # warm: Numba's cache, the file system's
            timed(command, source)
        times: dict[str, list[float]] = {name: [] for name in runs}
        order = list(runs)
        for _ in range(args.rounds):
            random.shuffle(order)
            for name in order:
                times[name].append(timed(*runs[name]))
    numpy_p50 = statistics.median(times["import numpy"])
    results = {
        "rounds": args.rounds,
        "heavy_modules_after_import_safeteleop": json.loads(heavy.replace("'", '"')),
        "cases": {
            name: {
                "p50_s": statistics.median(t),
                "p99_s": float(np.percentile(t, 99)),
                "ratio_to_import_numpy": statistics.median(t) / numpy_p50,
            }
            for name, t in times.items()
        },
    }
    rows = [
        f"| {name} | {c['p50_s']:.3f} | {c['p99_s']:.3f} | {c['ratio_to_import_numpy']:.2f} |"
        for name, c in results["cases"].items()
    ]
    title = (
        f"Start-up, fresh processes, {args.rounds} interleaved rounds (ratios: p50 over the "
        f"p50 of `import numpy` in the same rounds); `import safeteleop` loads of Numba, "
        f"SciPy, MuJoCo: {results['heavy_modules_after_import_safeteleop'] or 'none'}:"
    )
    table = markdown(title, ["case", "p50 (s)", "p99 (s)", "× import numpy"], rows)
    write(args.out, "startup", results, table)


if __name__ == "__main__":
    main()
