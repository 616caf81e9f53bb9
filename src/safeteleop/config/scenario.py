"""Scenarios: TOML files that describe an experiment, parsed and validated once.

A scenario names the obstacles, the start state, the control period, the
device, the operator and their plan, the force laws to compare and,
optionally, a disturbance. The paper's wall ships with the package
(``safeteleop/scenarios/paper_wall.toml``); :func:`load_scenario` reads any file
of the same form. Every malformed input is rejected with a
:class:`ScenarioError` that names the file, the field and what was expected.
Files are parsed with :mod:`tomllib`, never evaluated.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.law.barriers import Barrier, HalfSpace, Sphere, VerticalCylinder, as_barriers
from safeteleop.law.cbf_filter import DEFAULT_K
from safeteleop.law.generators import HapticGenerator, Method, create_generator
from safeteleop.law.storage import EnergyRate
from safeteleop.loop.channel import DISTRIBUTIONS, ChannelModel
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.faults import FaultPolicy
from safeteleop.loop.operator import IntentionPlan, OperatorModel
from safeteleop.loop.simulation import Gust

PAPER_WALL = "paper_wall"


class ScenarioError(ValueError):
    """A scenario file that does not describe a valid experiment."""


@dataclass(frozen=True)
class Condition:
    """One force law to fly: a method and its parameters.

    Parameters
    ----------
    label : str
        Name in tables, figures and file names.
    method : Method
        ``raw``, ``passivity`` or ``l2``.
    k : float
        Gain parameter (unused by ``raw``).
    E_max : float
        Tank capacity (``l2``).
    E0 : float
        Initial tank energy (``l2``).
    energy_rate : EnergyRate
        Storage rate (``l2``).
    k_v : float or None
        Storage scale; None means the paper's ``dt/(2k)``.
    """

    label: str
    method: Method
    k: float = 1.0
    E_max: float = 0.0
    E0: float = 0.0
    energy_rate: EnergyRate = EnergyRate.PAPER
    k_v: float | None = None
    params: tuple[tuple[str, float], ...] = ()

    def storage_scale(self, dt: float) -> float:
        """Return ``k_v`` (default ``dt/(2k)``).

        Parameters
        ----------
        dt : float
            Control period, s.

        Returns
        -------
        float
            The storage scale.
        """
        return dt / (2.0 * self.k) if self.k_v is None else self.k_v

    def create(self, barriers: Sequence[Barrier], dt: float,
               K: tuple[float, float]) -> HapticGenerator:
        """Return a fresh generator for this condition.

        Parameters
        ----------
        barriers : sequence of Barrier
            The obstacles.
        dt : float
            Control period, s.
        K : tuple of float
            CBF gains.

        Returns
        -------
        HapticGenerator
            The generator.
        """
        options: dict[str, Any] = dict(self.params)
        if self.method in (Method.RISK_FIELD, Method.TIME_TO_COLLISION):
            return create_generator(self.method, barriers, dt, **options)
        options["K"] = K
        if self.method in (Method.PASSIVITY, Method.L2, Method.PASSIVITY_TANK):
            options.update(k=self.k, k_v=self.storage_scale(dt))
        if self.method in (Method.L2, Method.PASSIVITY_TANK):
            options.update(E_max=self.E_max, E0=self.E0)
        if self.method is Method.L2:
            options.update(energy_rate=self.energy_rate)
        return create_generator(self.method, barriers, dt, **options)

    def as_dict(self) -> dict[str, Any]:
        """Return the condition's parameters as plain data."""
        return {"label": self.label, "method": self.method.value, "k": self.k,
                "E_max": self.E_max, "E0": self.E0, "energy_rate": self.energy_rate.value,
                **dict(self.params)}


@dataclass(frozen=True)
class Scenario:
    """A validated experiment (see the module docstring).

    Attributes
    ----------
    name, description : str
        What it is.
    source : pathlib.Path
        The file it came from.
    dt, duration : float
        Control period and flight time, s.
    K : tuple of float
        CBF gains.
    start_position, start_velocity : numpy.ndarray
        Initial UAV state.
    barriers : tuple of Barrier
        Obstacles.
    device : DeviceProfile
        The haptic device.
    operator : OperatorModel
        The simulated person.
    plan : IntentionPlan
        Their intention.
    conditions : tuple of Condition
        Force laws, with each L2 law expanded over ``energy_rates``.
    shadow_render : str
        Label of the condition rendered during the shadow flight.
    disturbance : Gust or None
        Optional wind gust.
    channel : ChannelModel
        The network between station and UAV (default: ideal).
    faults : FaultPolicy
        Watchdog timeouts.
    """

    name: str
    description: str
    source: Path
    dt: float
    duration: float
    K: tuple[float, float]
    start_position: np.ndarray
    start_velocity: np.ndarray
    barriers: tuple[Barrier, ...]
    device: DeviceProfile
    operator: OperatorModel
    plan: IntentionPlan
    conditions: tuple[Condition, ...]
    shadow_render: str
    disturbance: Gust | None = None
    channel: ChannelModel = field(default_factory=ChannelModel)
    faults: FaultPolicy = field(default_factory=FaultPolicy)

    @property
    def dim(self) -> int:
        """Position dimension m."""
        return int(self.start_position.shape[0])

    def condition(self, label: str) -> Condition:
        """Return the condition called ``label``.

        Parameters
        ----------
        label : str
            The label.

        Returns
        -------
        Condition
            The condition.
        """
        for condition in self.conditions:
            if condition.label == label:
                return condition
        raise KeyError(label)

    def shortened(self, duration: float) -> Scenario:
        """Return the same scenario flown for ``duration`` seconds only.

        Parameters
        ----------
        duration : float
            New flight time, s.

        Returns
        -------
        Scenario
            A copy.
        """
        return replace(self, duration=duration)


class _Table:
    """A TOML table being read, with the dotted path of its fields for messages."""

    def __init__(self, data: Any, path: str, source: Path) -> None:
        self.source = source
        self.path = path
        if not isinstance(data, dict):
            self.fail(path or "top level", "a table", data)
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def where(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, where: str, expected: str, got: Any) -> None:
        raise ScenarioError(f"{self.source}: field '{where}': expected {expected}, got {got!r}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ..., expected: str = "a value") -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise ScenarioError(
                    f"{self.source}: field '{self.where(key)}' is missing: expected {expected}")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., *, minimum: float | None = None,
               strict: bool = False, maximum: float | None = None) -> Any:
        bounds = ""
        if minimum is not None:
            bounds = f" {'>' if strict else '>='} {minimum:g}"
        if maximum is not None:
            bounds += f" and <= {maximum:g}"
        expected = f"a finite number{bounds}"
        value = self.raw(key, default, expected)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float) \
                or not math.isfinite(value):
            self.fail(self.where(key), expected, value)
        if minimum is not None and (value <= minimum if strict else value < minimum):
            self.fail(self.where(key), expected, value)
        if maximum is not None and value > maximum:
            self.fail(self.where(key), expected, value)
        return float(value)

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default, "true or false")
        if not isinstance(value, bool):
            self.fail(self.where(key), "true or false", value)
        return value

    def string(self, key: str, default: Any = ..., choices: Sequence[str] | None = None) -> str:
        expected = f"one of {list(choices)}" if choices else "a string"
        value = self.raw(key, default, expected)
        if not isinstance(value, str) or (choices is not None and value not in choices):
            self.fail(self.where(key), expected, value)
        return str(value)

    def vector(self, key: str, dim: int | None = None, default: Any = ...) -> np.ndarray:
        expected = f"a list of {dim} finite numbers" if dim else "a list of finite numbers"
        value = self.raw(key, default, expected)
        if not isinstance(value, list) or not value or (dim is not None and len(value) != dim) \
                or not all(isinstance(x, int | float) and not isinstance(x, bool)
                           and math.isfinite(x) for x in value):
            self.fail(self.where(key), expected, value)
        return np.array(value, dtype=float)

    def matrix(self, key: str, columns: int, rows: int | None = None) -> np.ndarray:
        expected = (f"a list of {rows if rows else 'n'} lists of {columns} finite numbers")
        value = self.raw(key, ..., expected)
        if not isinstance(value, list) or (rows is not None and len(value) != rows) or not all(
                isinstance(row, list) and len(row) == columns
                and all(isinstance(x, int | float) and not isinstance(x, bool)
                        and math.isfinite(x) for x in row) for row in value):
            self.fail(self.where(key), expected, value)
        return np.array(value, dtype=float)

    def table(self, key: str, optional: bool = False) -> _Table | None:
        if optional and key not in self.data:
            self.used.add(key)
            return None
        return _Table(self.raw(key, ..., "a table"), self.where(key), self.source)

    def tables(self, key: str) -> list[_Table]:
        value = self.raw(key, ..., "an array of tables")
        if not isinstance(value, list) or not value:
            self.fail(self.where(key), "a non-empty array of tables", value)
        return [_Table(item, f"{self.where(key)}[{i}]", self.source)
                for i, item in enumerate(value)]

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ScenarioError(
                f"{self.source}: unknown field(s) {', '.join(self.where(k) for k in unknown)}")


def _checked(table: _Table, where: str, build: Any) -> Any:
    """Run a constructor, reporting its ValueError against the scenario field."""
    try:
        return build()
    except ScenarioError:
        raise
    except ValueError as error:
        raise ScenarioError(f"{table.source}: field '{where}': {error}") from None


def _barrier(table: _Table, dim: int) -> Barrier:
    kind = table.string("type", choices=("half_space", "sphere", "vertical_cylinder"))
    barrier: Barrier
    if kind == "half_space":
        normal = table.vector("normal", dim)
        offset = table.number("offset")
        barrier = _checked(table, table.where("normal"), lambda: HalfSpace(normal, offset))
    elif kind == "sphere":
        center = table.vector("center", dim)
        radius = table.number("radius", minimum=0.0, strict=True)
        barrier = _checked(table, table.where("center"), lambda: Sphere(center, radius))
    else:
        center_xy = table.vector("center_xy", 2)
        radius = table.number("radius", minimum=0.0, strict=True)
        barrier = _checked(table, table.where("center_xy"),
                           lambda: VerticalCylinder(center_xy, radius))
    table.finish()
    return barrier


def _conditions(tables: list[_Table], rates: list[EnergyRate]) -> tuple[Condition, ...]:
    expanded: list[Condition] = []
    for table in tables:
        method = Method(table.string("method", choices=[m.value for m in Method]))
        k = table.number("k", 1.0, minimum=0.0, strict=True)
        E_max = table.number("E_max", 0.0, minimum=0.0)
        E0 = table.number("E0", 0.0, minimum=0.0)
        k_v = table.number("k_v", None, minimum=0.0)
        pinned = table.string("energy_rate", None, choices=("paper", "sampled")) \
            if table.has("energy_rate") else None
        label = table.string("label", None) if table.has("label") else None
        table.finish()
        if method is Method.RAW:
            base = label or "raw CBF"
            expanded.append(Condition(base, method))
        elif method is Method.PASSIVITY:
            expanded.append(Condition(label or f"passivity k={k:g}", method, k=k, k_v=k_v))
        else:
            base = label or f"L2 k={k:g} E_max={E_max:g}"
            for rate in ([EnergyRate(pinned)] if pinned else rates):
                suffix = "" if rate is EnergyRate.PAPER else " sampled"
                expanded.append(Condition(base + suffix, method, k=k, E_max=E_max, E0=E0,
                                          energy_rate=rate, k_v=k_v))
    labels = [c.label for c in expanded]
    duplicates = sorted({x for x in labels if labels.count(x) > 1})
    if duplicates:
        raise ScenarioError(f"{tables[0].source}: field 'conditions': labels must be unique, "
                            f"got duplicates {duplicates}")
    return tuple(expanded)


def parse_scenario(data: dict[str, Any], source: Path) -> Scenario:
    """Validate parsed TOML ``data`` as a scenario.

    Parameters
    ----------
    data : dict
        The parsed file.
    source : pathlib.Path
        Its path, for messages.

    Returns
    -------
    Scenario
        The experiment.
    """
    top = _Table(data, "", source)
    name = top.string("name")
    description = top.string("description", "")
    dt = top.number("dt", minimum=0.0, strict=True, maximum=1.0)
    duration = top.number("duration", minimum=0.0, strict=True, maximum=3600.0)
    gains = top.vector("K", 2, default=list(DEFAULT_K))
    if np.any(gains <= 0):
        top.fail("K", "two numbers > 0 (a Hurwitz polynomial)", gains.tolist())
    rate_names = top.raw("energy_rates", ["paper", "sampled"], "a list of energy rates")
    if not isinstance(rate_names, list) or not rate_names or any(
            r not in ("paper", "sampled") for r in rate_names):
        top.fail("energy_rates", "a non-empty list of 'paper' and/or 'sampled'", rate_names)
    rates = [EnergyRate(r) for r in rate_names]

    start = top.table("start")
    assert start is not None
    position = start.vector("position")
    dim = position.shape[0]
    if dim not in (2, 3):
        start.fail("start.position", "2 or 3 coordinates", position.tolist())
    velocity = start.vector("velocity", dim, default=[0.0] * dim)
    start.finish()

    barriers = tuple(_barrier(t, dim) for t in top.tables("barriers"))
    _checked(top, "barriers", lambda: as_barriers(barriers))

    device_table = top.table("device", optional=True)
    device = DeviceProfile()
    if device_table is not None:
        overrides: dict[str, Any] = {}
        for key in ("velocity_gain", "dead_zone_m", "force_scale", "peak_force_n",
                    "continuous_force_n", "servo_rate_hz", "force_rate_n_per_s",
                    "force_ramp_s", "thermal_time_constant_s"):
            if device_table.has(key):
                overrides[key] = device_table.number(key, minimum=0.0, strict=True)
        if device_table.has("workspace_half_m"):
            overrides["workspace_half_m"] = tuple(device_table.vector("workspace_half_m"))
        device_table.finish()
        device = _checked(top, "device", lambda: DeviceProfile(**overrides))
    if len(device.workspace_half_m) < dim:
        top.fail("device.workspace_half_m", f"at least {dim} half-extents",
                 list(device.workspace_half_m))

    operator_table = top.table("operator", optional=True)
    operator = OperatorModel()
    if operator_table is not None:
        fields = {}
        for key in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m"):
            if operator_table.has(key):
                fields[key] = operator_table.number(key, minimum=0.0, strict=True)
        for key in ("reaction_gain_m_per_n", "reaction_delay_s"):
            if operator_table.has(key):
                fields[key] = operator_table.number(key, minimum=0.0)
        operator_table.finish()
        operator = OperatorModel(**fields)

    plan_table = top.table("plan")
    assert plan_table is not None
    times = plan_table.vector("times")
    has_velocity = plan_table.has("velocity")
    if has_velocity == plan_table.has("displacement_m"):
        plan_table.fail("plan", "exactly one of 'velocity' (m/s) or 'displacement_m' (m)",
                        sorted(k for k in plan_table.data if k != "times"))
    key = "velocity" if has_velocity else "displacement_m"
    keyframes = plan_table.matrix(key, dim, times.shape[0])
    plan_table.finish()
    if has_velocity:
        plan = _checked(plan_table, "plan.times",
                        lambda: IntentionPlan.from_velocity(times, keyframes, device))
    else:
        plan = _checked(plan_table, "plan.times", lambda: IntentionPlan(times, keyframes))

    conditions = _conditions(top.tables("conditions"), rates)
    for condition in conditions:
        _checked(top, f"conditions ({condition.label})",
                 lambda c=condition: c.create(barriers, dt, (gains[0], gains[1])))

    shadow = top.table("shadow", optional=True)
    shadow_render = conditions[0].label
    if shadow is not None:
        shadow_render = shadow.string("render", choices=[c.label for c in conditions])
        shadow.finish()

    disturbance = None
    gust = top.table("disturbance", optional=True)
    if gust is not None:
        gust.string("type", choices=("gust",))
        start_s = gust.number("start_s", minimum=0.0)
        length = gust.number("duration_s", minimum=0.0, strict=True)
        acceleration = gust.vector("acceleration", dim)
        gust.finish()
        disturbance = Gust(start_s, length, tuple(acceleration))
    channel = channel_from(top.table("channel", optional=True))
    policy = FaultPolicy()
    fault_table = top.table("faults", optional=True)
    if fault_table is not None:
        options: dict[str, Any] = {key: fault_table.number(key, minimum=0.0, strict=True,
                                                           maximum=60.0)
                                   for key in ("stale_input_s", "stale_state_s",
                                               "stale_command_s") if fault_table.has(key)}
        if fault_table.has("rearm"):
            options["rearm"] = fault_table.boolean("rearm")
        fault_table.finish()
        policy = FaultPolicy(**options)
    top.finish()
    return Scenario(name=name, description=description, source=source, dt=dt,
                    duration=duration, K=(float(gains[0]), float(gains[1])),
                    start_position=position, start_velocity=velocity, barriers=barriers,
                    device=device, operator=operator, plan=plan, conditions=conditions,
                    shadow_render=shadow_render, disturbance=disturbance, channel=channel,
                    faults=policy)


def channel_from(table: _Table | None) -> ChannelModel:
    """Return the :class:`~safeteleop.loop.channel.ChannelModel` of a ``[channel]`` table.

    Parameters
    ----------
    table : _Table or None
        The table (None: the ideal link).

    Returns
    -------
    ChannelModel
        The link.
    """
    if table is None:
        return ChannelModel()
    options: dict[str, Any] = {}
    for key in ("delay_s", "jitter_s"):
        if table.has(key):
            options[key] = table.number(key, minimum=0.0, maximum=60.0)
    for key, upper in (("loss", 0.99), ("duplicate", 1.0), ("reorder", 1.0)):
        if table.has(key):
            options[key] = table.number(key, minimum=0.0, maximum=upper)
    if table.has("burst"):
        options["burst"] = table.number("burst", minimum=0.0, maximum=1e6)
    if table.has("distribution"):
        options["distribution"] = table.string("distribution", choices=DISTRIBUTIONS)
    if table.has("seed"):
        seed = table.number("seed", minimum=0.0, maximum=2.0**63 - 1)
        if seed != int(seed):
            table.fail(table.where("seed"), "a whole number >= 0", table.data["seed"])
        options["seed"] = int(seed)
    table.finish()
    return _checked(table, table.path, lambda: ChannelModel(**options))


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load a scenario file (default: the paper's wall shipped with the package).

    Parameters
    ----------
    path : str or pathlib.Path, optional
        A TOML file, or the name of a shipped scenario (``"paper_wall"``).

    Returns
    -------
    Scenario
        The validated experiment.

    Raises
    ------
    ScenarioError
        Naming the file, the field and what was expected.
    """
    if path is None or (isinstance(path, str) and path == PAPER_WALL):
        shipped = resources.files("safeteleop.config") / "scenarios" / f"{PAPER_WALL}.toml"
        source = Path(str(shipped))
    else:
        source = Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioError(f"{source}: cannot be read: {error.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{source}: not valid TOML: {error}") from None
    return parse_scenario(data, source)
