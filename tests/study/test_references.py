"""The numbers of ``reproduce``, the study and the benchmarks' workloads, against references.

The references in ``tests/references/`` were written by the code before a change that
must not change them (a restructuring), and are compared to the last digit that the
floating-point arithmetic of one machine keeps (relative 1e-9). A change that means to
change the numbers writes them again, on purpose, and says why in its commit::

    SAFETELEOP_WRITE_REFERENCES=1 python -m pytest tests/study/test_references.py

Only the public names of :mod:`safeteleop` and the benchmarks' own workload functions are
used here, so the same file runs on the code before and after a restructuring.
"""

import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import safeteleop as stp

HERE = Path(__file__).resolve().parent
REFERENCES = HERE / "references"
BENCHMARKS = HERE.parents[1] / "benchmarks"
WRITE = bool(os.environ.get("SAFETELEOP_WRITE_REFERENCES"))
RTOL = 1e-9
ATOL = 1e-12


def plain(value):
    """``value`` as JSON data: arrays as lists, NaN and infinities as strings."""
    if isinstance(value, dict):
        return {str(key): plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [plain(item) for item in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def compare(actual, expected, where="$"):
    """Assert ``actual`` equals ``expected`` (numbers to ``RTOL``), naming the first change."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict), f"{where}: expected a table, got {actual!r}"
        assert sorted(actual) == sorted(expected), (
            f"{where}: keys {sorted(set(actual) ^ set(expected))} added or removed"
        )
        for key in expected:
            compare(actual[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), (
            f"{where}: expected {len(expected)} items, got {actual!r:.200}"
        )
        for i, (a, e) in enumerate(zip(actual, expected, strict=True)):
            compare(a, e, f"{where}[{i}]")
    elif isinstance(expected, bool) or not isinstance(expected, int | float):
        assert actual == expected, f"{where}: {actual!r} != {expected!r}"
    else:
        assert isinstance(actual, int | float) and not isinstance(actual, bool), (
            f"{where}: expected a number, got {actual!r}"
        )
        assert math.isclose(actual, expected, rel_tol=RTOL, abs_tol=ATOL), (
            f"{where}: {actual!r} != {expected!r}"
        )


def check(name, values):
    """Compare ``values`` with ``references/NAME.json`` (or write it, on purpose)."""
    path = REFERENCES / f"{name}.json"
    data = plain(values)
    if WRITE:
        REFERENCES.mkdir(exist_ok=True)
        path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        pytest.skip(f"wrote {path}")
    compare(data, json.loads(path.read_text()))


def without_runtime(metrics):
    """``metrics`` without what a clock measures (run time) or where a file lies (its path)."""
    if isinstance(metrics, dict):
        return {
            key: without_runtime(value)
            for key, value in metrics.items()
            if key not in ("runtime_s", "source")
        }
    if isinstance(metrics, list):
        return [without_runtime(value) for value in metrics]
    return metrics


@pytest.mark.slow
def test_reproduce_gives_the_reference_numbers(paper):
    _, _, metrics = paper
    check("reproduce", without_runtime(json.loads(json.dumps(plain(metrics)))))


@pytest.mark.slow
def test_the_study_gives_the_reference_numbers():
    """The shipped stability study with two operators per group (``sweep --size 2``)."""
    from safeteleop.config.sweep import load_sweep, shortened
    from safeteleop.study.sweep import run_sweep

    columns = run_sweep(shortened(load_sweep(), 2), local=True)
    check("study", {name: np.asarray(values).tolist() for name, values in columns.items()})


def benchmark(name):
    """Import the benchmark module ``name`` (a script beside its ``reporting`` helper)."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(BENCHMARKS))


def stepped(generator, states):
    """Forces, reference forces and tanks of ``generator`` stepped over ``states`` one by one."""
    P, V, X = states
    rows = []
    for p, v, x2d in zip(P, V, X, strict=True):
        F = generator.step(p, v, x2d)
        rows.append([*F, *generator.reference_force, float(generator.energy)])
    return np.array(rows)


def test_the_haptic_step_workloads_give_the_reference_numbers():
    bench = benchmark("haptic_step_bench")
    rng = np.random.default_rng(0)
    wall = stp.HalfSpace((0.0, -1.0), 4.0)
    states = bench.wall_states(rng, 300)
    values = {}
    for backend in ("numba", "numpy"):
        generator = stp.L2GainGenerator(
            wall, bench.DT, k=bench.K_L2, E_max=bench.E_MAX, backend=backend
        )
        values[f"one wall ({backend})"] = stepped(generator, states)
    tank, forces = 0.0, []
    for p, v, x2d in zip(*states, strict=True):
        F, tank = bench.plain_numpy_step(p, v, x2d, tank, wall.normal, wall.offset)
        forces.append([*F, tank])
    values["one wall (plain NumPy)"] = np.array(forces)
    spheres = bench.sphere_field()
    field = bench.field_states(rng, 300)
    values["ten spheres"] = stepped(
        stp.L2GainGenerator(spheres, bench.DT, k=bench.K_L2, E_max=bench.E_MAX), field
    )
    big = bench.wall_states(rng, 2000)
    batch = stp.L2GainGenerator(wall, bench.DT, k=bench.K_L2, E_max=bench.E_MAX)
    values["batch"] = [batch.step(*big), batch.energy]
    F_ref = stp.reference_force(big[0], big[1], big[2], wall, bench.DT)
    values["public kernels"] = list(
        stp.l2_projection(
            F_ref, big[2], big[1], np.zeros(2000), bench.K_L2, bench.K_V, bench.DT, bench.E_MAX
        )
    )
    check("haptic_step", values)


def test_the_batch_and_mujoco_workloads_give_the_reference_numbers():
    scenario = stp.load_scenario()
    law = scenario.condition(scenario.shadow_render).law
    population = stp.sample_population(40, 1, device=scenario.device, duration=8.0)
    result = stp.simulate_batch(
        law,
        scenario.barriers,
        population,
        scenario.device,
        8.0,
        dt=scenario.dt,
        K=scenario.K,
        start_position=scenario.start_position,
        start_velocity=scenario.start_velocity,
        gains=False,
    )
    values = {
        name: np.asarray(getattr(result, name))
        for name in (
            "force_energy",
            "bound",
            "margin",
            "max_force",
            "min_distance_m",
            "collided",
            "rms_force_error",
            "time_to_goal_s",
        )
    }
    run = scenario.shortened(12.0).simulate(law)
    values["simulate"] = {
        name: np.asarray(getattr(run, name))[::2]
        for name in ("p", "v", "x2d", "F", "F_ref", "energy")
    }
    check("batch", values)


@pytest.mark.slow
def test_the_mujoco_workload_gives_the_reference_numbers():
    scenario = stp.load_scenario().shortened(8.0)
    law = scenario.condition(scenario.shadow_render).law
    run = scenario.simulate(law, scenario.plant("mujoco"))
    check(
        "mujoco",
        {
            name: np.asarray(getattr(run, name))[::2]
            for name in ("p", "v", "x2d", "F", "F_ref", "energy")
        },
    )
