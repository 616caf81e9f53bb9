"""Running a sweep: its tasks in this process, on a local Dask cluster or on any Dask cluster.

Tasks (:class:`~safeteleop.config.sweep.SweepTask`) are pure functions of their
description, so they run alike here (``local``), on a ``dask.distributed`` cluster using
every core, or on any Dask cluster (``--scheduler ADDRESS``) — the distribution is
Dask's, not ours. Each task samples its operators and flies them with
:func:`~safeteleop.loop.batch.simulator.simulate_batch`; :func:`run_sweep` returns one row per run
(the columns of ``results.csv``); the report is :mod:`safeteleop.study.report`'s.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.sweep import SweepConfig, SweepTask
from safeteleop.law.projection.l2_gain import l2_holds
from safeteleop.loop.batch.probe import stability_probe
from safeteleop.loop.batch.simulator import simulate_batch
from safeteleop.loop.operator import Nudge, small_gain_number
from safeteleop.loop.population import PROFILES, sample_population
from safeteleop.study.characteristics import CharacteristicsTally
from safeteleop.study.linear import linear_boundaries


def run_task(task: SweepTask) -> dict[str, np.ndarray]:
    """Fly one task and return its per-run columns.

    Parameters
    ----------
    task : SweepTask
        The work.

    Returns
    -------
    dict of str to numpy.ndarray
        Columns of ``results.csv`` for these runs.
    """
    scenario = task.scenario
    device = scenario.device
    direction = -task.scene.barriers[0].gradient(scenario.start_position)
    # Each chunk has its own operators, the same for every condition (paired).
    seed = np.random.SeedSequence([task.seed, PROFILES.index(task.profile), task.chunk])
    ranges: dict[str, Any] = dict(task.ranges)
    population = sample_population(
        task.size,
        int(seed.generate_state(1)[0]),
        device=device,
        duration=task.duration,
        direction=direction,
        profile=task.profile,
        **ranges,
    )
    # Packet fates are paired too: operator i of chunk c has the same stream in every group.
    law = task.condition.law
    n = task.size
    flight: dict[str, Any] = dict(
        dt=task.dt,
        K=scenario.K,
        start_position=scenario.start_position,
        start_velocity=scenario.start_velocity,
        channel=task.channel,
        faults=scenario.faults,
        loops=task.chunk * 10**7 + np.arange(n),
    )
    probed: dict[str, np.ndarray] = {}
    tally = CharacteristicsTally(task.scene.barriers, n, law.k)

    def observe(i: int, signals: dict[str, np.ndarray]) -> None:  # the quiet flights'
        tally.add(*(signals[name][:n] for name in ("p", "v", "x2d", "F", "F_ref")))

    if task.probe is None:
        result = simulate_batch(
            law, task.scene.barriers, population, device, task.duration, observe=observe, **flight
        )
    else:  # every run twice, once pushed away from the obstacle; the quiet one's metrics
        spec = task.probe
        nudge = Nudge(spec.start_s, spec.duration_s, tuple(-spec.force_n * direction))
        probe = stability_probe(
            law,
            task.scene.barriers,
            population,
            device,
            task.duration,
            nudge=nudge,
            window_s=spec.window_s,
            observe=observe,
            **flight,
        )
        result = probe.runs.select(np.arange(n))
        probed = {
            "empirical_gain": probe.empirical_gain,
            "decay": probe.decay,
            "growth_rate": probe.growth_rate,
            "lasting": probe.diverging,
            "probe_collided": probe.collided,
            "linear_boundary": linear_boundaries(
                population.mass_kg,
                population.damping_ns_per_m,
                population.stiffness_n_per_m,
                population.reaction_gain_m_per_n,
                population.reaction_delay_s,
                device,
                task.dt,
                authority=law.authority,
            ),
        }
    columns: dict[str, np.ndarray] = {
        "scene": np.full(n, task.scene.name),
        "profile": np.full(n, task.profile),
        "method": np.full(n, law.method.value),
        "authority": np.full(n, law.authority.value),
        "condition": np.full(n, task.condition.label),
        "k": np.full(n, law.k),
        "E_max": np.full(n, law.E_max),
        "energy_rate": np.full(n, law.energy_rate.value),
        "dt": np.full(n, task.dt),
        "operator": task.chunk * 10**7 + np.arange(n),
        "mass_kg": population.mass_kg,
        "damping_ns_per_m": population.damping_ns_per_m,
        "stiffness_n_per_m": population.stiffness_n_per_m,
        "reaction_gain_m_per_n": population.reaction_gain_m_per_n,
        "reaction_delay_s": population.reaction_delay_s,
        "force_scale": population.force_scale,
        "gamma_h": result.gamma_h,
        "small_gain_number": small_gain_number(population.force_scale, result.gamma_h, law.k),
        "channel": np.full(n, task.channel.describe()),
        "delay_s": np.full(n, task.channel.delay_s),
        "jitter_s": np.full(n, task.channel.jitter_s),
        "loss": np.full(n, task.channel.loss),
        "lost_packets": result.lost,
        "stale_state": result.stale_state,
        "stale_command": result.stale_command,
        "paused_fraction": result.paused_fraction,
    }
    for name in (
        "force_energy",
        "bound",
        "margin",
        "max_force",
        "min_distance_m",
        "collided",
        "rms_force_error",
        "oscillation",
        "unbounded",
        "oscillating",
        "bounded",
        "override_energy",
        "max_debt",
        "time_to_goal_s",
    ):
        columns[name] = np.asarray(getattr(result, name))
    characteristics = tally.result()
    c3 = l2_holds(result.margin, result.bound)
    closeness, speed = characteristics.grows()
    columns.update(
        c1=characteristics.c1(),
        c2=characteristics.c2(),
        c3=c3,
        c4=characteristics.c4(law.guaranteed, c3),
        c2_closeness=closeness,
        c2_speed=speed,
    )
    columns.update(probed)
    return columns


#: How long ``run_sweep`` waits for a scheduler given by address before it gives up, s.
SCHEDULER_TIMEOUT_S = 10.0


#: A local Dask cluster pays only with at least this many cores and closed loops: below,
#: its start-up costs more than it saves (measured here: 58.8 s on 2 cores for a sweep that
#: ran in 7.9 s in this process, with byte-identical results).
CLUSTER_MIN_CORES = 4
CLUSTER_MIN_LOOPS = 50_000


def where_to_run(
    config: SweepConfig,
    scheduler: str | None = None,
    local: bool = False,
    cluster: bool = False,
    cores: int | None = None,
) -> tuple[str, str]:
    """Decide where a sweep runs: ``"scheduler"``, ``"cluster"`` or ``"local"``, and why.

    A scheduler address wins, then ``local`` or ``cluster`` as asked; by default the sweep
    runs in this process unless the machine has :data:`CLUSTER_MIN_CORES` cores and the
    sweep :data:`CLUSTER_MIN_LOOPS` closed loops, where a local cluster pays.
    """
    import os

    cores = cores or os.cpu_count() or 1
    loops = sum(task.size for task in config.tasks())
    if scheduler is not None:
        return "scheduler", f"{loops:,} closed loops on the Dask scheduler at {scheduler}"
    if local:
        return "local", f"{loops:,} closed loops in this process (--local)"
    if cluster:
        return "cluster", f"{loops:,} closed loops on a local Dask cluster of {cores} workers"
    if cores >= CLUSTER_MIN_CORES and loops >= CLUSTER_MIN_LOOPS:
        return "cluster", (
            f"{loops:,} closed loops on a local Dask cluster of {cores} "
            "workers (--local to stay in this process)"
        )
    return "local", (
        f"{loops:,} closed loops in this process ({cores} cores: a Dask cluster "
        "would not pay; --cluster to start one)"
    )


def run_sweep(
    config: SweepConfig,
    scheduler: str | None = None,
    local: bool = False,
    progress: Callable[[int, int], None] | None = None,
    status: Callable[[str], None] | None = None,
    on_task: Callable[[int, dict[str, np.ndarray]], None] | None = None,
) -> dict[str, np.ndarray]:
    """Run every task and return the concatenated columns.

    Parameters
    ----------
    config : SweepConfig
        The sweep.
    scheduler : str, optional
        Address of a Dask scheduler; default a local cluster with one worker per core.
    local : bool
        Run the tasks in this process instead (no Dask).
    progress : callable, optional
        Called with ``(done, total)``.
    status : callable, optional
        Called with a line on the cluster's start and its dashboard link.
    on_task : callable, optional
        Called with each finished task's index and columns, as it finishes (so that a
        sweep cut short keeps what was done: :func:`finished_columns`).

    Returns
    -------
    dict of str to numpy.ndarray
        One entry per column, one row per run.
    """
    tasks = config.tasks()
    report = progress or (lambda done, total: None)
    results: list[dict[str, np.ndarray]] = []
    if local:
        for i, task in enumerate(tasks):
            results.append(run_task(task))
            if on_task is not None:
                on_task(i, results[-1])
            report(i + 1, len(tasks))
    else:
        try:
            from dask.distributed import Client, LocalCluster, as_completed
        except ImportError as error:
            raise ImportError(
                "a sweep on a Dask cluster needs dask.distributed (pip install "
                "'safeteleop[sweep]'; in a clone, make demo installs it); "
                "--local runs it in this process"
            ) from error

        say = status or (lambda _line: None)
        cluster = None
        if scheduler is None:
            import importlib.util
            import os

            workers = os.cpu_count() or 1
            say(f"starting a local Dask cluster of {workers} workers")
            # Its dashboard needs bokeh; it binds to this machine only.
            dashboard = "127.0.0.1:0" if importlib.util.find_spec("bokeh") is not None else None
            cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=dashboard
            )
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
            except OSError as error:
                raise ConnectionError(
                    f"no Dask scheduler answered at {scheduler} within "
                    f"{SCHEDULER_TIMEOUT_S:g} s ({error})"
                ) from None
        else:
            client = Client(cluster)
        link = getattr(client, "dashboard_link", None)
        say(
            f"Dask dashboard: {link}"
            if link and (cluster is None or dashboard)
            else "Dask dashboard: none (pip install bokeh for one)"
        )
        try:
            futures = client.map(run_task, tasks, pure=True)
            index = {future.key: i for i, future in enumerate(futures)}
            ordered: list[dict[str, np.ndarray] | None] = [None] * len(tasks)
            for done, future in enumerate(as_completed(futures), start=1):
                i = index[future.key]
                ordered[i] = future.result()
                if on_task is not None:
                    on_task(i, ordered[i])  # type: ignore[arg-type]
                report(done, len(tasks))
            results = [r for r in ordered if r is not None]
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return finished_columns(dict(enumerate(results)))


def finished_columns(finished: dict[int, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Return the columns of the finished tasks ``{index: columns}``, in task order.

    Parameters
    ----------
    finished : dict
        Each finished task's columns by its index.

    Returns
    -------
    dict of str to numpy.ndarray
        One row per run of those tasks.
    """
    results = [finished[i] for i in sorted(finished)]
    return {key: np.concatenate([r[key] for r in results]) for key in results[0]}


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read the columns :func:`write_csv` wrote (booleans, numbers and text as they were).

    Parameters
    ----------
    path : pathlib.Path
        A ``results.csv``.

    Returns
    -------
    dict of str to numpy.ndarray
        The results.
    """
    with path.open(newline="") as stream:
        rows = list(csv.reader(stream))
    if not rows:
        raise ValueError(f"{path}: empty, not a sweep's results")
    names, values = rows[0], list(zip(*rows[1:], strict=True)) if rows[1:] else []
    columns: dict[str, np.ndarray] = {}
    for index, name in enumerate(names):
        cells = values[index] if values else ()
        if cells and set(cells) <= {"True", "False"}:
            columns[name] = np.array([cell == "True" for cell in cells])
            continue
        try:
            columns[name] = np.array([float(cell) for cell in cells])
        except ValueError:
            columns[name] = np.array(cells)
    return columns


def write_csv(columns: dict[str, np.ndarray], path: Path) -> None:
    """Write the columns as CSV (header, one row per run).

    Parameters
    ----------
    columns : dict of str to numpy.ndarray
        The results.
    path : pathlib.Path
        The file.
    """
    names = list(columns)
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(names)
        for row in zip(*(columns[name].tolist() for name in names), strict=True):
            writer.writerow(row)
