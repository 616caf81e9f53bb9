"""Sweeps: many operators × force laws × parameters, with a report.

A sweep file (TOML, parsed and validated like a scenario) names a base scenario
(obstacles, start, dt, K, device), a population of random operators, the force
laws with lists of parameters to cross, optional extra obstacle scenes, and the
flight length. Every (scene, profile, condition, dt) group flies the *same*
operators (paired comparison), cut into tasks of ``chunk`` loops; tasks are pure
functions of their description, so they run alike in this process, on a local
``dask.distributed`` cluster using every core, or on any Dask cluster
(``--scheduler ADDRESS``) — the distribution is Dask's, not ours.

Outputs: ``results.csv`` (one row per run), ``report.md`` (tables), and figures.
"""

from __future__ import annotations

import csv
import itertools
import math
import tomllib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.scenario import (
    Condition,
    Scenario,
    ScenarioError,
    _barrier,
    _Table,
    channel_from,
    load_scenario,
)
from safeteleop.law.barriers import Barrier
from safeteleop.law.generators import Method
from safeteleop.law.storage import EnergyRate
from safeteleop.loop.batch import PROFILES, sample_population, simulate_batch
from safeteleop.loop.channel import ChannelModel

RANGE_KEYS = ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m", "reaction_gain_m_per_n",
              "reaction_delay_s", "force_scale")
BASELINE_PARAMS = {"risk_field": ("max_force", "max_deceleration", "look_ahead_s",
                                  "critical_radius_m"),
                   "time_to_collision": ("max_force", "horizon_s"),
                   "saturation": ("max_force",)}


@dataclass(frozen=True)
class Scene:
    """Obstacles to fly among (the base scenario's, or an extra scene of the sweep)."""

    name: str
    barriers: tuple[Barrier, ...]


@dataclass(frozen=True)
class SweepTask:
    """One unit of work: a chunk of one group's operators. Pure data (picklable)."""

    scene: Scene
    profile: str
    condition: Condition
    dt: float
    seed: int
    chunk: int
    size: int
    duration: float
    scenario: Scenario = field(repr=False)
    ranges: tuple[tuple[str, tuple[float, float]], ...] = ()
    channel: ChannelModel = field(default_factory=ChannelModel)


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep file."""

    name: str
    source: Path
    scenario: Scenario
    duration: float
    seed: int
    size: int
    chunk: int
    profiles: tuple[str, ...]
    ranges: tuple[tuple[str, tuple[float, float]], ...]
    conditions: tuple[Condition, ...]
    dts: tuple[float, ...]
    scenes: tuple[Scene, ...]
    channels: tuple[ChannelModel, ...] = (ChannelModel(),)

    def tasks(self) -> list[SweepTask]:
        """Return every task of the sweep, in a fixed order.

        Returns
        -------
        list of SweepTask
            The tasks.
        """
        tasks = []
        chunks = math.ceil(self.size / self.chunk)
        for scene, profile, condition, dt, channel in itertools.product(
                self.scenes, self.profiles, self.conditions, self.dts, self.channels):
            for index in range(chunks):
                size = min(self.chunk, self.size - index * self.chunk)
                tasks.append(SweepTask(scene, profile, condition, dt, self.seed, index, size,
                                       self.duration, self.scenario, self.ranges, channel))
        return tasks


def _list(table: _Table, key: str, default: list[Any]) -> list[Any]:
    value = table.raw(key, default, "a value or a list")
    return value if isinstance(value, list) else [value]


def _conditions(tables: list[_Table]) -> tuple[Condition, ...]:
    conditions: list[Condition] = []
    for table in tables:
        name = table.string("method", choices=[m.value for m in Method])
        method = Method(name)
        ks = _list(table, "k", [1.0])
        e_maxes = _list(table, "E_max", [0.0 if method is Method.L2 else 0.05])
        rates = _list(table, "energy_rate", ["paper"])
        params = {key: table.number(key) for key in BASELINE_PARAMS.get(name, ())
                  if table.has(key)}
        table.finish()
        for value, where in ((ks, "k"), (e_maxes, "E_max")):
            if not value or any(isinstance(x, bool) or not isinstance(x, int | float)
                                or not math.isfinite(x) or x < 0 for x in value):
                table.fail(table.where(where), "numbers >= 0 (or a list of them)", value)
        if any(k <= 0 for k in ks):
            table.fail(table.where("k"), "numbers > 0", ks)
        if any(r not in ("paper", "sampled") for r in rates):
            table.fail(table.where("energy_rate"), "'paper' and/or 'sampled'", rates)
        packed = tuple(sorted(params.items()))
        if method in (Method.RAW, Method.RISK_FIELD, Method.TIME_TO_COLLISION,
                      Method.SATURATION):
            label = name + "".join(f" {k}={v:g}" for k, v in packed)
            conditions.append(Condition(label, method, params=packed))
            continue
        for k, e_max, rate in itertools.product(ks, e_maxes, rates):
            if method is Method.PASSIVITY:
                conditions.append(Condition(f"passivity k={k:g}", method, k=float(k)))
            elif method is Method.PASSIVITY_TANK:
                conditions.append(Condition(f"passivity_tank k={k:g} E_max={e_max:g}", method,
                                            k=float(k), E_max=float(e_max)))
            else:
                suffix = "" if rate == "paper" else " sampled"
                conditions.append(Condition(f"L2 k={k:g} E_max={e_max:g}{suffix}", method,
                                            k=float(k), E_max=float(e_max),
                                            energy_rate=EnergyRate(rate)))
    unique: dict[str, Condition] = {}
    for condition in conditions:
        unique.setdefault(condition.label, condition)
    return tuple(unique.values())


def load_sweep(path: str | Path | None = None) -> SweepConfig:
    """Load a sweep file (default: the stability study shipped with the package).

    Parameters
    ----------
    path : str or pathlib.Path, optional
        A TOML file, or the name of a shipped sweep (``"stability"``).

    Returns
    -------
    SweepConfig
        The validated sweep.
    """
    if path is None or (isinstance(path, str) and not path.endswith(".toml")):
        name = path or "stability"
        source = Path(str(resources.files("safeteleop.config") / "sweeps" / f"{name}.toml"))
    else:
        source = Path(path)
    try:
        data = tomllib.loads(source.read_text(encoding="utf-8"))
    except OSError as error:
        raise ScenarioError(f"{source}: cannot be read: {error.strerror}") from None
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{source}: not valid TOML: {error}") from None
    top = _Table(data, "", source)
    name = top.string("name")
    base = top.string("scenario", "paper_wall")
    scenario_path = base if base == "paper_wall" else str((source.parent / base).resolve())
    scenario = load_scenario(scenario_path)
    duration = top.number("duration", scenario.duration, minimum=0.0, strict=True,
                          maximum=3600.0)
    seed = int(top.number("seed", 0.0, minimum=0.0))
    chunk = int(top.number("chunk", 2000.0, minimum=1.0))
    population = top.table("population")
    assert population is not None
    size = int(population.number("size", minimum=1.0, maximum=1e7))
    profiles = _list(population, "profiles", list(PROFILES))
    if not profiles or any(p not in PROFILES for p in profiles):
        population.fail("population.profiles", f"a list of {list(PROFILES)}", profiles)
    ranges = []
    for key in RANGE_KEYS:
        if population.has(key):
            bounds = population.vector(key, 2)
            if bounds[0] > bounds[1] or bounds[0] < 0 or (key not in (
                    "reaction_gain_m_per_n", "reaction_delay_s") and bounds[0] <= 0):
                population.fail(f"population.{key}", "[low, high] with 0 < low <= high",
                                bounds.tolist())
            ranges.append((key, (float(bounds[0]), float(bounds[1]))))
    population.finish()
    dts = _list(top, "dt", [scenario.dt])
    if any(isinstance(d, bool) or not isinstance(d, int | float) or not 0 < d <= 1
           for d in dts):
        top.fail("dt", "control periods in (0, 1] s", dts)
    conditions = _conditions(top.tables("methods"))
    scenes = [Scene(scenario.name, scenario.barriers)]
    if top.has("scenes"):
        for table in top.tables("scenes"):
            scene_name = table.string("name")
            barriers = tuple(_barrier(t, scenario.dim) for t in table.tables("barriers"))
            table.finish()
            scenes.append(Scene(scene_name, barriers))
    channels = _channels(top.table("channel", optional=True), scenario.channel)
    top.finish()
    for condition, dt in itertools.product(conditions, dts):
        try:
            condition.create(scenes[0].barriers, float(dt), scenario.K)
        except ValueError as error:
            raise ScenarioError(f"{source}: field 'methods' ({condition.label}, dt={dt:g}): "
                                f"{error}") from None
    return SweepConfig(name, source, scenario, duration, seed, size, chunk, tuple(profiles),
                       tuple(ranges), conditions, tuple(float(d) for d in dts), tuple(scenes),
                       channels)


def _channels(table: _Table | None, base: ChannelModel) -> tuple[ChannelModel, ...]:
    """Every channel variant of a ``[channel]`` table whose entries may be lists (crossed)."""
    if table is None:
        return (base,)
    keys = list(table.data)
    values = [table.data[key] if isinstance(table.data[key], list) else [table.data[key]]
              for key in keys]
    for key, options in zip(keys, values, strict=True):
        if not options:
            table.fail(table.where(key), "a value or a non-empty list", options)
    variants = []
    for combination in itertools.product(*values):
        variant = _Table(dict(zip(keys, combination, strict=True)), table.path, table.source)
        variants.append(channel_from(variant))
    table.used.update(keys)
    table.finish()
    return tuple(dict.fromkeys(variants))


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
    population = sample_population(task.size, int(seed.generate_state(1)[0]), device=device,
                                   duration=task.duration, direction=direction,
                                   profile=task.profile,
                                   **dict(task.ranges))  # type: ignore[arg-type]
    # Packet fates are paired too: operator i of chunk c has the same stream in every group.
    result = simulate_batch(task.condition, task.scene.barriers, task.dt, scenario.K,
                            population, device, task.duration,
                            start_position=scenario.start_position,
                            start_velocity=scenario.start_velocity, channel=task.channel,
                            faults=scenario.faults,
                            loops=task.chunk * 10**7 + np.arange(task.size))
    n = task.size
    columns: dict[str, np.ndarray] = {
        "scene": np.full(n, task.scene.name), "profile": np.full(n, task.profile),
        "method": np.full(n, task.condition.method.value),
        "condition": np.full(n, task.condition.label), "k": np.full(n, task.condition.k),
        "E_max": np.full(n, task.condition.E_max),
        "energy_rate": np.full(n, task.condition.energy_rate.value),
        "dt": np.full(n, task.dt), "operator": task.chunk * 10**7 + np.arange(n),
        "mass_kg": population.mass_kg, "damping_ns_per_m": population.damping_ns_per_m,
        "stiffness_n_per_m": population.stiffness_n_per_m,
        "reaction_gain_m_per_n": population.reaction_gain_m_per_n,
        "reaction_delay_s": population.reaction_delay_s,
        "force_scale": population.force_scale, "gamma_h": result.gamma_h,
        "small_gain_number": population.force_scale * result.gamma_h / task.condition.k,
        "channel": np.full(n, task.channel.describe()),
        "delay_s": np.full(n, task.channel.delay_s),
        "jitter_s": np.full(n, task.channel.jitter_s),
        "loss": np.full(n, task.channel.loss),
        "lost_packets": result.lost, "stale_state": result.stale_state,
        "stale_command": result.stale_command, "paused_fraction": result.paused_fraction,
    }
    for name in ("force_energy", "bound", "margin", "max_force", "min_distance_m",
                 "collided", "rms_force_error", "oscillation", "unbounded", "oscillating",
                 "bounded"):
        columns[name] = np.asarray(getattr(result, name))
    return columns


def run_sweep(config: SweepConfig, scheduler: str | None = None, local: bool = False,
              progress: Callable[[int, int], None] | None = None) -> dict[str, np.ndarray]:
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
            report(i + 1, len(tasks))
    else:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler is None:
            import os

            cluster = LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1,
                                   processes=True, dashboard_address=None)
        client = Client(scheduler or cluster)
        try:
            futures = client.map(run_task, tasks, pure=True)
            index = {future.key: i for i, future in enumerate(futures)}
            ordered: list[dict[str, np.ndarray] | None] = [None] * len(tasks)
            for done, future in enumerate(as_completed(futures), start=1):
                ordered[index[future.key]] = future.result()
                report(done, len(tasks))
            results = [r for r in ordered if r is not None]
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return {key: np.concatenate([r[key] for r in results]) for key in results[0]}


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


def summarise(columns: dict[str, np.ndarray], by: Sequence[str],
              where: np.ndarray | None = None) -> list[dict[str, Any]]:
    """Return one summary row per group of ``by`` (fractions and medians).

    Parameters
    ----------
    columns : dict of str to numpy.ndarray
        The results.
    by : sequence of str
        Grouping columns.
    where : numpy.ndarray, optional
        Row mask.

    Returns
    -------
    list of dict
        Rows with ``runs``, ``bounded``, ``collided``, ``violated`` (L2 margin < 0),
        ``median_max_force``, ``median_rms_error``.
    """
    mask = np.ones(len(columns["bounded"]), dtype=bool) if where is None else where
    keys = sorted({tuple(columns[b][i] for b in by) for i in np.flatnonzero(mask)},
                  key=lambda key: tuple(str(x) for x in key))
    rows = []
    for key in keys:
        group = mask.copy()
        for name, value in zip(by, key, strict=True):
            group &= columns[name] == value
        rows.append({**dict(zip(by, key, strict=True)), "runs": int(group.sum()),
                     "bounded": float(columns["bounded"][group].mean()),
                     "collided": float(columns["collided"][group].mean()),
                     "violated": float((columns["margin"][group] < 0).mean()),
                     "median_max_force": float(np.median(columns["max_force"][group])),
                     "median_rms_error": float(np.median(columns["rms_force_error"][group]))})
    return rows


def _table(rows: Iterable[dict[str, Any]], names: Sequence[str]) -> str:
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    for row in rows:
        cells = []
        for name in names:
            value = row[name]
            cells.append(f"{value:.1%}" if name in ("bounded", "collided", "violated", "paused",
                                                     "diverged")
                         else f"{value:.3g}" if isinstance(value, float) else str(value))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_report(config: SweepConfig, columns: dict[str, np.ndarray], out: Path,
                 runtime_s: float) -> str:
    """Write ``report.md`` and its figures; return the Markdown.

    Parameters
    ----------
    config : SweepConfig
        The sweep.
    columns : dict of str to numpy.ndarray
        The results.
    out : pathlib.Path
        Output folder.
    runtime_s : float
        Wall time of the sweep, s.

    Returns
    -------
    str
        The report.
    """
    from safeteleop.study.figures import plot_stability

    base = (columns["scene"] == config.scenes[0].name) & (
        columns["channel"] == config.channels[0].describe())
    figure = out / "stability.png"
    plot_stability(columns, base, figure)
    stability = []
    for row in summarise(columns, ("profile", "condition"), base):
        group = base & (columns["profile"] == row["profile"]) & (
            columns["condition"] == row["condition"])
        projected = columns["method"][group][0] in ("l2", "passivity", "passivity_tank")
        number = columns["small_gain_number"]
        cells = {}
        for name, band in (("bounded, c_F·γ_h/k < 0.9", number < 0.9),
                           ("bounded, 0.9–1", (number >= 0.9) & (number < 1.0)),
                           ("bounded, ≥ 1", number >= 1.0)):
            inside = group & band
            cells[name] = (f"{columns['bounded'][inside].mean():.1%} of {int(inside.sum())}"
                           if projected and inside.any() else "—")
        stability.append({**row, **cells})
    l2 = base & (columns["method"] == "l2")
    rates = summarise(columns, ("energy_rate",), l2) if l2.any() else []
    baselines = summarise(columns, ("scene", "condition"))
    text = [f"# Sweep `{config.name}`", "",
            f"{len(columns['bounded']):,} closed loops ({config.size:,} operators × "
            f"{len(config.conditions)} force laws × {len(config.profiles)} intention profiles "
            f"× {len(config.dts)} control periods × {len(config.scenes)} scenes), "
            f"{config.duration:g} s each, in {runtime_s:.0f} s. Base scenario: "
            f"`{config.scenario.name}`.", "",
            "**Criterion.** A run is *bounded* unless its speed exceeds three times the "
            "device's largest command (or becomes non-finite) or, over the final 2 s where "
            "every intention holds a constant command, its velocity's RMS deviation exceeds "
            "0.1 m/s (sustained oscillation). *Violated*: the L2 inequality's margin is "
            "negative. The small-gain number is `c_F γ_h / k`.", "",
            "## Stability against the small-gain condition", "",
            f"![bounded fraction against the small-gain number]({figure.name})", "",
            _table(stability, ("profile", "condition", "runs", "bounded",
                               "bounded, c_F·γ_h/k < 0.9", "bounded, 0.9–1", "bounded, ≥ 1",
                               "collided")), "",
            "Near the limit (0.9–1) the small-gain theorem still bounds the loop's L2 gain, "
            "but an oscillation can decay too slowly to fade within the flight, so the "
            "finite-time criterion may flag it.", ""]
    if rates:
        text += ["## The L2 inequality: paper rate against sampled rate", "",
                 _table(rates, ("energy_rate", "runs", "violated", "bounded")), ""]
    text += ["## Every force law on every scene", "",
             _table(baselines, ("scene", "condition", "runs", "bounded", "collided",
                                "violated", "median_max_force", "median_rms_error")), ""]
    if len(config.channels) > 1:
        text += network_report(config, columns, out)
    report = "\n".join(text)
    (out / "report.md").write_text(report)
    return report


#: A group whose bounded fraction falls below this has stopped being bounded.
BOUNDED_LEVEL = 0.95
#: The network section counts operators with ``c_F γ_h`` below this (k = 1 small gain).
COVERED = 0.9


def critical_delays(columns: dict[str, np.ndarray], where: np.ndarray) -> list[dict[str, Any]]:
    """Return, per force law and loss (and jitter), the delay at which the loop stops being bounded.

    That is the smallest swept delay whose bounded fraction is below
    :data:`BOUNDED_LEVEL` (None when every swept delay stays above it).

    Parameters
    ----------
    columns : dict of str to numpy.ndarray
        The results.
    where : numpy.ndarray
        Row mask (the base scene).

    Returns
    -------
    list of dict
        ``condition``, ``loss``, ``jitter_s``, ``critical_delay_s``, ``max_delay_s``.
    """
    rows = []
    for condition, loss, jitter in sorted({(columns["condition"][i], columns["loss"][i],
                                            columns["jitter_s"][i])
                                           for i in np.flatnonzero(where)}):
        group = where & (columns["condition"] == condition) & (columns["loss"] == loss) & (
            columns["jitter_s"] == jitter)
        delays = np.unique(columns["delay_s"][group])
        critical = None
        for delay in delays:
            inside = group & (columns["delay_s"] == delay)
            if columns["bounded"][inside].mean() < BOUNDED_LEVEL:
                critical = float(delay)
                break
        rows.append({"condition": str(condition), "loss": float(loss), "jitter_s": float(jitter),
                     "critical_delay_s": critical, "max_delay_s": float(delays.max())})
    return rows


def network_report(config: SweepConfig, columns: dict[str, np.ndarray], out: Path) -> list[str]:
    """Write ``network.png`` and return the report's section on delay and loss.

    Parameters
    ----------
    config : SweepConfig
        The sweep.
    columns : dict of str to numpy.ndarray
        The results.
    out : pathlib.Path
        Output folder.

    Returns
    -------
    list of str
        Markdown lines.
    """
    from safeteleop.study.figures import plot_network

    # Operators the small-gain theorem covers with k = 1 on an ideal link (the same ones
    # for every law): what remains unbounded is the network's doing.
    covered = columns["force_scale"] * columns["gamma_h"] < COVERED
    scene = (columns["scene"] == config.scenes[0].name) & covered
    plot_network(columns, scene, out / "network.png", BOUNDED_LEVEL)
    table = []
    for row in critical_delays(columns, scene):
        critical = row["critical_delay_s"]
        table.append({**row, "critical_delay_s": (f"{critical:g} s" if critical is not None
                                                  else f"> {row['max_delay_s']:g} s")})
    groups = summarise(columns, ("condition", "delay_s", "loss"), scene)
    for row in groups:
        group = scene & (columns["condition"] == row["condition"]) & (
            columns["delay_s"] == row["delay_s"]) & (columns["loss"] == row["loss"])
        row["median_margin"] = float(np.median(columns["margin"][group]))
        row["median_min_distance_m"] = float(np.median(columns["min_distance_m"][group]))
        row["diverged"] = float(columns["unbounded"][group].mean())
        row["stale_state_onsets"] = float(columns["stale_state"][group].mean())
        row["paused"] = float(columns["paused_fraction"][group].mean())
    policy = config.scenario.faults
    return ["## Delay and packet loss", "",
            f"Channel variants on the UAV state and command links (crossed): one-way delay "
            f"{sorted({c.delay_s for c in config.channels})} s × loss "
            f"{sorted({c.loss for c in config.channels})}"
            + (f" × jitter {sorted({c.jitter_s for c in config.channels})} s"
               if len({c.jitter_s for c in config.channels}) > 1 else "")
            + f". Watchdogs: UAV state stale "
            f"after {policy.stale_state_s:g} s, command after {policy.stale_command_s:g} s "
            f"(then command zero, force ramped off). A delay alone never trips them (a steady "
            f"stream is fresh); losses do. Only the "
            f"{int(scene.sum() / max(len(config.conditions) * len(config.channels), 1)):,} "
            f"operators with c_F·γ_h < {COVERED:g} (inside the small-gain condition for "
            f"k = 1 on an ideal link) are counted, the same ones for every law.", "",
            "![delay and loss against boundedness, distance and L2 margin](network.png)", "",
            f"**Delay at which each loop stops being bounded** (bounded fraction below "
            f"{BOUNDED_LEVEL:.0%}):", "",
            _table(table, ("condition", "loss", "jitter_s", "critical_delay_s")), "",
            _table(groups, ("condition", "delay_s", "loss", "runs", "bounded", "diverged",
                            "collided", "violated", "median_margin", "median_min_distance_m",
                            "stale_state_onsets", "paused")), "",
            "*diverged*: speed above three times the largest command (or non-finite); "
            "*bounded* also asks for no sustained oscillation over the final 2 s, and on a "
            "lossy link the watchdog's stops (command zero while the state is stale) are "
            "velocity changes too, so part of the drop with loss is stop-and-go rather "
            "than instability — *diverged* is the blow-up alone. *violated*: the L2 "
            "inequality's margin is negative: with delay the law projects against a "
            "velocity the UAV had, not the one it has, so the paper's guarantee no longer "
            "holds by construction; this is what the table measures. *paused*: fraction of "
            "control steps in the safe state (or waiting for the first state).", ""]


def shortened(config: SweepConfig, size: int, duration: float | None = None) -> SweepConfig:
    """Return ``config`` with ``size`` operators (and optionally a shorter flight).

    Parameters
    ----------
    config : SweepConfig
        The sweep.
    size : int
        Operators per group.
    duration : float, optional
        Flight length, s.

    Returns
    -------
    SweepConfig
        A copy.
    """
    return replace(config, size=size, chunk=min(config.chunk, size),
                   duration=duration or config.duration)
