"""Sweep files: many operators × force laws × parameters, parsed and validated once.

A sweep file (TOML, read like a scenario) names a base scenario (obstacles, start, dt,
K, device), a population of random operators, the force laws with lists of parameters
to cross, optional extra obstacle scenes, channel variants (lists crossed), and the
flight length. :meth:`SweepConfig.tasks` cuts it into :class:`SweepTask` s: every
(scene, profile, condition, dt, channel) group flies the *same* operators (paired
comparison), in chunks of ``chunk`` loops. Running them is :mod:`safeteleop.study.sweep`'s.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from safeteleop.config.laws import Condition, law_from, law_values
from safeteleop.config.scenario import Scenario, load_scenario
from safeteleop.config.schema import RANGE_KEYS, SWEEP, section
from safeteleop.config.sections import barrier_from, channel_from, check_start
from safeteleop.config.toml import ScenarioError, Table, read_toml
from safeteleop.law.authority import Authority
from safeteleop.law.cbf.barriers import Barrier
from safeteleop.loop.channel import ChannelModel
from safeteleop.loop.operator import OperatorModel
from safeteleop.loop.population import PROFILES

#: The largest value of each operator field (its own range, as OperatorModel declares it).
OPERATOR_MAXIMA = {
    spec.name: spec.metadata["maximum"]
    for spec in fields(OperatorModel)
    if spec.metadata.get("maximum") is not None
}
TOP = section(SWEEP, "")
POPULATION = section(SWEEP, "population")
PROBE = section(SWEEP, "probe")
SCENES = section(SWEEP, "scenes")


@dataclass(frozen=True)
class Scene:
    """Obstacles to fly among (the base scenario's, or an extra scene of the sweep)."""

    name: str
    barriers: tuple[Barrier, ...]


@dataclass(frozen=True)
class ProbeSpec:
    """The ``[probe]`` of a sweep: every run is flown twice, once pushed on the stylus.

    The push (:class:`~safeteleop.loop.operator.Nudge`) is a half-sine of ``force_n`` N
    away from the scene's first obstacle, from ``start_s`` for ``duration_s``; the
    response is judged over windows of ``window_s``
    (:func:`~safeteleop.loop.batch.probe.stability_probe`).
    """

    start_s: float = PROBE["start_s"].default
    duration_s: float = PROBE["duration_s"].default
    force_n: float = PROBE["force_n"].default
    window_s: float = PROBE["window_s"].default

    def fits(self, duration: float) -> bool:
        """Whether a flight of ``duration`` s has four windows after the push."""
        return self.start_s + self.duration_s + 4 * self.window_s <= duration + 1e-9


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
    probe: ProbeSpec | None = None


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
    probe: ProbeSpec | None = None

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
            self.scenes, self.profiles, self.conditions, self.dts, self.channels
        ):
            for index in range(chunks):
                size = min(self.chunk, self.size - index * self.chunk)
                tasks.append(
                    SweepTask(
                        scene,
                        profile,
                        condition,
                        dt,
                        self.seed,
                        index,
                        size,
                        self.duration,
                        self.scenario,
                        self.ranges,
                        channel,
                        self.probe,
                    )
                )
        return tasks


def _list(table: Table, key: str, default: list[Any]) -> list[Any]:
    value = table.raw(key, default, "a value or a list")
    return value if isinstance(value, list) else [value]


def _conditions(tables: list[Table]) -> tuple[Condition, ...]:
    """Read the ``[[methods]]``: every combination of the listed values, once per label."""
    unique: dict[str, Condition] = {}
    for table in tables:
        method, combinations = law_values(table, crossed=True)
        table.finish()
        for values in combinations:
            law = law_from(table, method, values)
            unique.setdefault(law.label, Condition.of(law))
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
    data = read_toml(source)
    top = Table(data, "", source)
    name = top.read(TOP["name"])
    base = top.read(TOP["scenario"])
    scenario_path = base if base == "paper_wall" else str((source.parent / base).resolve())
    scenario = load_scenario(scenario_path)
    duration = top.read(TOP["duration"])
    duration = scenario.duration if duration is None else duration
    seed = top.read(TOP["seed"])
    chunk = top.read(TOP["chunk"])
    population = top.table("population")
    assert population is not None
    size = population.read(POPULATION["size"])
    profiles = _list(population, "profiles", POPULATION["profiles"].default)
    if not profiles or any(p not in PROFILES for p in profiles):
        population.fail("population.profiles", f"a list of {list(PROFILES)}", profiles)
    ranges = []
    for key in RANGE_KEYS:  # [low, high] of an operator field, within its own range
        if population.has(key):
            bounds = population.vector(key, 2)
            largest = OPERATOR_MAXIMA.get(key)
            if (
                bounds[0] > bounds[1]
                or bounds[0] < 0
                or (key not in ("reaction_gain_m_per_n", "reaction_delay_s") and bounds[0] <= 0)
                or (largest is not None and bounds[1] > largest)
            ):
                limit = f" <= {largest:g}" if largest is not None else ""
                population.fail(
                    f"population.{key}", f"[low, high] with 0 < low <= high{limit}", bounds.tolist()
                )
            ranges.append((key, (float(bounds[0]), float(bounds[1]))))
    population.finish()
    dts = _list(top, "dt", [scenario.dt])
    longest = float(TOP["dt"].maximum or 1.0)
    if any(
        isinstance(d, bool) or not isinstance(d, int | float) or not 0 < d <= longest for d in dts
    ):
        top.fail("dt", f"control periods in (0, {longest:g}] s", dts)
    conditions = _conditions(top.tables("methods"))
    scenes = [Scene(scenario.name, scenario.barriers)]
    if top.has("scenes"):
        for table in top.tables("scenes"):
            scene_name = table.read(SCENES["name"])
            barriers = tuple(barrier_from(t, scenario.dim) for t in table.tables("barriers"))
            check_start(table, barriers, scenario.start_position)
            table.finish()
            scenes.append(Scene(scene_name, barriers))
    channels = _channels(top.table("channel", optional=True), scenario.channel)
    probe = _probe(top.table("probe", optional=True), duration)
    top.finish()
    for condition, dt in itertools.product(conditions, dts):
        try:
            condition.law.create(scenes[0].barriers, float(dt), scenario.K)
        except ValueError as error:
            raise ScenarioError(
                f"{source}: field 'methods' ({condition.label}, dt={dt:g}): {error}"
            ) from None
    return SweepConfig(
        name,
        source,
        scenario,
        duration,
        seed,
        size,
        chunk,
        tuple(profiles),
        tuple(ranges),
        conditions,
        tuple(float(d) for d in dts),
        tuple(scenes),
        channels,
        probe,
    )


def _probe(table: Table | None, duration: float) -> ProbeSpec | None:
    """Return the ``[probe]`` table, checked to fit in the flight (None: no probe)."""
    if table is None:
        return None
    spec = ProbeSpec(**{key.name: table.read(key) for key in PROBE.keys})
    table.finish()
    if not spec.fits(duration):
        table.fail(
            "probe.start_s",
            f"a push that ends four windows before the flight's end ({duration:g} s)",
            spec.start_s,
        )
    return spec


def _channels(table: Table | None, base: ChannelModel) -> tuple[ChannelModel, ...]:
    """Every channel variant of a ``[channel]`` table whose entries may be lists (crossed)."""
    if table is None:
        return (base,)
    keys = list(table.data)
    values = [
        table.data[key] if isinstance(table.data[key], list) else [table.data[key]] for key in keys
    ]
    for key, options in zip(keys, values, strict=True):
        if not options:
            table.fail(table.where(key), "a value or a non-empty list", options)
    variants = []
    for combination in itertools.product(*values):
        variant = Table(dict(zip(keys, combination, strict=True)), table.path, table.source)
        variants.append(channel_from(variant))
    table.used.update(keys)
    table.finish()
    return tuple(dict.fromkeys(variants))


def under_authorities(config: SweepConfig, authorities: Sequence[str]) -> SweepConfig:
    """Return ``config`` with every force law flown under each of ``authorities``.

    Parameters
    ----------
    config : SweepConfig
        The sweep.
    authorities : sequence of str
        ``"operator"`` and/or ``"shared"`` (in this order in the result).

    Returns
    -------
    SweepConfig
        A copy whose conditions are the file's laws, once per authority (labels of
        shared laws end in `` shared``).
    """
    laws = list(
        dict.fromkeys(
            dataclasses.replace(c.law, authority=Authority.OPERATOR) for c in config.conditions
        )
    )
    conditions = tuple(
        Condition.of(dataclasses.replace(law, authority=Authority.parse(who)))
        for who in authorities
        for law in laws
    )
    return replace(config, conditions=conditions)


def shortened(config: SweepConfig, size: int, duration: float | None = None) -> SweepConfig:
    """Return ``config`` with ``size`` operators (and optionally a shorter flight).

    Parameters
    ----------
    config : SweepConfig
        The sweep.
    size : int
        Operators per group.
    duration : float, optional
        Flight length, s (a probe that no longer fits in it is dropped).

    Returns
    -------
    SweepConfig
        A copy.
    """
    flight = duration or config.duration
    probe = config.probe if config.probe is not None and config.probe.fits(flight) else None
    return replace(config, size=size, chunk=min(config.chunk, size), duration=flight, probe=probe)
