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

import dataclasses
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.laws import AUTHORITIES, Condition, law_from, law_values
from safeteleop.config.toml import ScenarioError, Table, checked, read_toml
from safeteleop.law.authority import Authority
from safeteleop.law.barriers import (
    Barrier,
    HalfSpace,
    Sphere,
    VerticalCylinder,
    as_barriers,
    barrier_values,
    inflate,
)
from safeteleop.law.cbf_filter import DEFAULT_K
from safeteleop.law.registry import Law, parameter_names
from safeteleop.law.storage import EnergyRate
from safeteleop.loop.channel import DISTRIBUTIONS, ChannelModel
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.faults import FaultPolicy
from safeteleop.loop.operator import IntentionPlan, OperatorModel, SimulatedOperator
from safeteleop.loop.plants import Gust, Plant, make_plant
from safeteleop.loop.simulation import SimulationResult, simulate

__all__ = [
    "PAPER_WALL",
    "Condition",
    "Scenario",
    "ScenarioError",
    "barrier_from",
    "channel_from",
    "check_start",
    "load_scenario",
    "parse_scenario",
]

PAPER_WALL = "paper_wall"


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
        The obstacles as the CBF, the checks and the metrics see them: grown by the
        airframe's radius (:attr:`airframe_radius`), so ``h ≥ 0`` means the whole
        airframe is clear.
    device : DeviceProfile
        The haptic device.
    operator : OperatorModel
        The simulated person.
    plan : IntentionPlan
        Their intention.
    conditions : tuple of Condition
        Force laws, with each L2 law expanded over ``energy_rates`` and every law over
        ``authorities`` (who flies the UAV: ``"operator"``, the paper, by default;
        ``"shared"`` conditions are labelled `` shared``).
    shadow_render : str
        Label of the condition rendered during the shadow flight.
    disturbance : Gust or None
        Optional wind gust.
    channel : ChannelModel
        The network between station and UAV (default: ideal).
    faults : FaultPolicy
        Watchdog timeouts.
    vehicle_radius : float or None
        The airframe's radius around its centre, m, as the file gives it (``vehicle_radius``);
        None: the plant's own (0 for the double integrator, the rotor tips for MuJoCo),
        resolved by :meth:`for_plant`.
    airframe_radius : float
        The radius the barriers are grown by, m.
    obstacles : tuple of Barrier
        The obstacles' own geometry (what a plant builds and a page draws); empty when
        the barriers are not grown.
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
    vehicle_radius: float | None = None
    airframe_radius: float = 0.0
    obstacles: tuple[Barrier, ...] = ()

    @property
    def geometry(self) -> tuple[Barrier, ...]:
        """The obstacles' own shapes (not grown by the airframe)."""
        return self.obstacles or self.barriers

    def for_plant(self, kind: str) -> Scenario:
        """Return this scenario with its barriers grown by the airframe of plant ``kind``.

        The file's ``vehicle_radius`` if it gives one, else the plant's own
        (:data:`~safeteleop.loop.plants.AIRFRAME_RADII`: 0 for the double integrator, the
        paper's point model; the rotor tips for the MuJoCo quadrotor).
        """
        from safeteleop.loop.plants import airframe_radius

        radius = self.vehicle_radius if self.vehicle_radius is not None else airframe_radius(kind)
        geometry = self.geometry
        grown = inflate(geometry, radius)
        heights = barrier_values(grown, self.start_position)
        if not np.all(heights > 0.0):
            index = int(np.argmin(heights))
            raise ValueError(
                f"{self.name}: with an airframe radius of {radius:g} m the start "
                f"is not clear of barriers[{index}] (h = {heights[index]:.6g} m)"
            )
        return replace(
            self, barriers=grown, airframe_radius=radius, obstacles=geometry if radius else ()
        )

    @property
    def dim(self) -> int:
        """Position dimension m."""
        return int(self.start_position.shape[0])

    @property
    def authorities(self) -> tuple[Authority, ...]:
        """The authorities the conditions fly under, in order."""
        return tuple(dict.fromkeys(c.law.authority for c in self.conditions))

    def with_authority(self, authority: Authority | str) -> Scenario:
        """Return this scenario with only the conditions flown under ``authority``.

        Parameters
        ----------
        authority : Authority or str
            ``"operator"`` or ``"shared"``.

        Returns
        -------
        Scenario
            A copy; its shadow flight renders the shadow condition's twin under
            ``authority``.

        Raises
        ------
        ValueError
            If no condition flies under ``authority``.
        """
        who = Authority.parse(authority)
        kept = tuple(c for c in self.conditions if c.law.authority is who)
        if not kept:
            raise ValueError(
                f"{self.name}: no condition flies under authority "
                f"{who.value!r} (the file's authorities: "
                f"{[a.value for a in self.authorities]})"
            )
        return replace(self, conditions=kept, shadow_render=self.shadow_label(who))

    def shadow_label(self, authority: Authority | str) -> str:
        """Return the label of the condition the shadow flight renders under ``authority``.

        The shadow condition itself, or its twin with the same law under ``authority``
        (the first condition of that authority when it has none).
        """
        who = Authority.parse(authority)
        rendered = self.condition(self.shadow_render).law
        if rendered.authority is who:
            return self.shadow_render
        twin = dataclasses.replace(rendered, authority=who)
        for condition in self.conditions:
            if condition.law == twin:
                return condition.label
        return next(c.label for c in self.conditions if c.law.authority is who)

    def condition(self, label: str) -> Condition:
        """Return the condition called ``label`` (``KeyError`` if none is)."""
        for condition in self.conditions:
            if condition.label == label:
                return condition
        raise KeyError(label)

    def plant(self, kind: str = "point") -> Plant:
        """Return a fresh plant of ``kind`` (``point`` or ``mujoco``) among these obstacles.

        Parameters
        ----------
        kind : str
            :data:`~safeteleop.loop.plants.PLANTS`.

        Returns
        -------
        Plant
            The plant.
        """
        return make_plant(kind, self.geometry, self.start_position)

    def simulate(
        self,
        law: Law,
        plant: Plant | str = "point",
        **options: Any,
    ) -> SimulationResult:
        """Fly this scenario's operator with ``law`` (:func:`~safeteleop.loop.simulation.simulate`).

        Parameters
        ----------
        law : Law
            The force law.
        plant : Plant or str
            A plant, or the kind of a fresh one (:meth:`plant`).
        **options : Any
            Keyword options of ``simulate``, over the scenario's own (start state,
            disturbance, channel, fault policy).

        Returns
        -------
        SimulationResult
            The recorded run.
        """
        settings: dict[str, Any] = {
            "dt": self.dt,
            "K": self.K,
            "start_position": self.start_position,
            "start_velocity": self.start_velocity,
            "disturbance": self.disturbance,
            "channel": self.channel,
            "faults": self.faults,
            **options,
        }
        operator = SimulatedOperator(self.operator, self.plan, self.device)
        return simulate(
            law,
            self.barriers,
            self.plant(plant) if isinstance(plant, str) else plant,
            operator,
            self.device,
            self.duration,
            **settings,
        )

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

        Raises
        ------
        ValueError
            If ``duration`` is shorter than one control period or longer than the scenario.
        """
        if not self.dt <= duration <= self.duration:  # NaN fails too
            raise ValueError(
                f"duration must be between one control period ({self.dt:g} s) "
                f"and the scenario's {self.duration:g} s, got {duration!r}"
            )
        return replace(self, duration=duration)


def barrier_from(table: Table, dim: int) -> Barrier:
    """Return the obstacle of a ``[[barriers]]`` table.

    Parameters
    ----------
    table : Table
        The table (``type`` and the shape's fields).
    dim : int
        Position dimension m.

    Returns
    -------
    Barrier
        The obstacle.
    """
    kind = table.string("type", choices=("half_space", "sphere", "vertical_cylinder"))
    barrier: Barrier
    if kind == "half_space":
        normal = table.vector("normal", dim)
        offset = table.number("offset")
        barrier = checked(table, table.where("normal"), lambda: HalfSpace(normal, offset))
    elif kind == "sphere":
        center = table.vector("center", dim)
        radius = table.number("radius", minimum=0.0, strict=True)
        barrier = checked(table, table.where("center"), lambda: Sphere(center, radius))
    else:
        center_xy = table.vector("center_xy", 2)
        radius = table.number("radius", minimum=0.0, strict=True)
        barrier = checked(
            table, table.where("center_xy"), lambda: VerticalCylinder(center_xy, radius)
        )
    table.finish()
    return barrier


def _conditions(
    tables: list[Table], rates: list[EnergyRate], authorities: list[Authority]
) -> tuple[Condition, ...]:
    """Read the ``[[conditions]]``, each law under each of ``authorities``.

    A law with an ``energy_rate`` flies each of ``rates``; a table that names its own
    ``authority`` is flown once, under it.
    """
    expanded: list[Condition] = []
    for turn, who in enumerate(authorities):
        for table in tables:
            method, (values,) = law_values(table)
            label = table.string("label") if table.has("label") else None
            table.finish()
            if "authority" in values and turn:
                continue  # a condition that names its authority is flown once, under it
            variants = [{"authority": who.value, **values}]
            if "energy_rate" in parameter_names(method) and "energy_rate" not in values:
                variants = [{**variants[0], "energy_rate": rate.value} for rate in rates]
            for options in variants:
                law = law_from(table, method, options)
                suffix = (" sampled" if law.energy_rate is EnergyRate.SAMPLED else "") + (
                    " shared" if law.authority is Authority.SHARED else ""
                )
                expanded.append(Condition(law.label if label is None else label + suffix, law))
    labels = [c.label for c in expanded]
    duplicates = sorted({x for x in labels if labels.count(x) > 1})
    if duplicates:
        raise ScenarioError(
            f"{tables[0].source}: field 'conditions': labels must be unique, "
            f"got duplicates {duplicates}"
        )
    return tuple(expanded)


def check_start(top: Table, barriers: tuple[Barrier, ...], position: np.ndarray) -> None:
    """Refuse a start that is not strictly inside the safe set (so the set is not empty).

    Parameters
    ----------
    top : Table
        The table to report against (field ``start.position``).
    barriers : tuple of Barrier
        The obstacles.
    position : numpy.ndarray
        The start, m.
    """
    heights = barrier_values(barriers, position)
    for index, h in enumerate(heights):
        if not h > 0.0:
            top.fail(
                "start.position",
                f"a point strictly inside the safe set, but barriers"
                f"[{index}] has h = {h:.6g} m there",
                position.tolist(),
            )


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
    top = Table(data, "", source)
    name = top.string("name")
    description = top.string("description", "")
    dt = top.number("dt", minimum=0.0, strict=True, maximum=1.0)
    duration = top.number("duration", minimum=0.0, strict=True, maximum=3600.0)
    gains = top.vector("K", 2, default=list(DEFAULT_K))
    if np.any(gains <= 0):
        top.fail("K", "two numbers > 0 (a Hurwitz polynomial)", gains.tolist())
    rate_names = top.raw("energy_rates", ["paper", "sampled"], "a list of energy rates")
    if (
        not isinstance(rate_names, list)
        or not rate_names
        or any(r not in ("paper", "sampled") for r in rate_names)
    ):
        top.fail("energy_rates", "a non-empty list of 'paper' and/or 'sampled'", rate_names)
    rates = [EnergyRate(r) for r in rate_names]
    authority_names = top.raw("authorities", ["operator"], "a list of authorities")
    if (
        not isinstance(authority_names, list)
        or not authority_names
        or any(a not in AUTHORITIES for a in authority_names)
        or len(set(authority_names)) != len(authority_names)
    ):
        top.fail(
            "authorities", f"a non-empty list of distinct {list(AUTHORITIES)}", authority_names
        )
    authorities = [Authority(a) for a in authority_names]

    start = top.table("start")
    assert start is not None
    position = start.vector("position")
    dim = position.shape[0]
    if dim not in (2, 3):
        start.fail("start.position", "2 or 3 coordinates", position.tolist())
    velocity = start.vector("velocity", dim, default=[0.0] * dim)
    start.finish()

    geometry = tuple(barrier_from(t, dim) for t in top.tables("barriers"))
    checked(top, "barriers", lambda: as_barriers(geometry))
    # The airframe's radius around its centre: the barriers are grown by it.
    vehicle_radius = top.number("vehicle_radius", None, minimum=0.0, maximum=100.0)
    radius = 0.0 if vehicle_radius is None else float(vehicle_radius)
    barriers = inflate(geometry, radius)

    device_table = top.table("device", optional=True)
    device = DeviceProfile()
    if device_table is not None:
        overrides: dict[str, Any] = device_table.bounded_fields(DeviceProfile)
        if device_table.has("force_rate_n_per_s"):
            overrides["force_rate_n_per_s"] = device_table.number(
                "force_rate_n_per_s", minimum=0.0, strict=True
            )
        if device_table.has("workspace_half_m"):
            overrides["workspace_half_m"] = tuple(device_table.vector("workspace_half_m"))
        device_table.finish()
        device = checked(top, "device", lambda: DeviceProfile(**overrides))
    if len(device.workspace_half_m) < dim:
        top.fail(
            "device.workspace_half_m", f"at least {dim} half-extents", list(device.workspace_half_m)
        )
    checked(top, "dt", lambda: device.ticks_per(dt))
    check_start(top, barriers, position)

    operator_table = top.table("operator", optional=True)
    operator = OperatorModel()
    if operator_table is not None:
        fields = operator_table.bounded_fields(OperatorModel)
        operator_table.finish()
        operator = OperatorModel(**fields)

    plan_table = top.table("plan")
    assert plan_table is not None
    times = plan_table.vector("times")
    has_velocity = plan_table.has("velocity")
    if has_velocity == plan_table.has("displacement_m"):
        plan_table.fail(
            "plan",
            "exactly one of 'velocity' (m/s) or 'displacement_m' (m)",
            sorted(k for k in plan_table.data if k != "times"),
        )
    key = "velocity" if has_velocity else "displacement_m"
    keyframes = plan_table.matrix(key, dim, times.shape[0])
    plan_table.finish()
    if has_velocity:
        plan = checked(
            plan_table, "plan.times", lambda: IntentionPlan.from_velocity(times, keyframes, device)
        )
    else:
        plan = checked(plan_table, "plan.times", lambda: IntentionPlan(times, keyframes))

    conditions = _conditions(top.tables("conditions"), rates, authorities)
    for condition in conditions:
        checked(
            top,
            f"conditions ({condition.label})",
            lambda c=condition: c.law.create(barriers, dt, (gains[0], gains[1])),
        )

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
        options: dict[str, Any] = dict(fault_table.bounded_fields(FaultPolicy))
        if fault_table.has("rearm"):
            options["rearm"] = fault_table.boolean("rearm")
        fault_table.finish()
        policy = FaultPolicy(**options)
    top.finish()
    return Scenario(
        name=name,
        description=description,
        source=source,
        dt=dt,
        duration=duration,
        K=(float(gains[0]), float(gains[1])),
        start_position=position,
        start_velocity=velocity,
        barriers=barriers,
        device=device,
        operator=operator,
        plan=plan,
        conditions=conditions,
        shadow_render=shadow_render,
        disturbance=disturbance,
        channel=channel,
        faults=policy,
        vehicle_radius=vehicle_radius,
        airframe_radius=radius,
        obstacles=geometry if radius else (),
    )


def channel_from(table: Table | None) -> ChannelModel:
    """Return the :class:`~safeteleop.loop.channel.ChannelModel` of a ``[channel]`` table.

    Parameters
    ----------
    table : Table or None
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
    return checked(table, table.path, lambda: ChannelModel(**options))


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
    data = read_toml(source)
    return parse_scenario(data, source)
