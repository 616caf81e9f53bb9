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

from safeteleop.config.laws import AUTHORITIES, Condition
from safeteleop.config.schema import SCENARIO, section
from safeteleop.config.sections import (
    barrier_from,
    channel_from,
    check_start,
    conditions_from,
    device_from,
    disturbance_from,
    faults_from,
    operator_from,
    plan_from,
)
from safeteleop.config.toml import ScenarioError, Table, checked, read_toml
from safeteleop.law.authority import Authority
from safeteleop.law.cbf.barriers import (
    Barrier,
    as_barriers,
    barrier_values,
    inflate,
)
from safeteleop.law.projection.storage import EnergyRate
from safeteleop.law.registry import Law
from safeteleop.loop.channel import ChannelModel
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
    "load_scenario",
    "parse_scenario",
]

PAPER_WALL = "paper_wall"
TOP = section(SCENARIO, "")
START = section(SCENARIO, "start")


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


def parse_scenario(data: dict[str, Any], source: Path) -> Scenario:
    """Validate parsed TOML ``data`` as a scenario (its keys: :data:`~.schema.SCENARIO`).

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
    name = top.read(TOP["name"])
    description = top.read(TOP["description"])
    dt = top.read(TOP["dt"])
    duration = top.read(TOP["duration"])
    gains = top.read(TOP["K"])
    if np.any(gains <= 0):
        top.fail("K", "two numbers > 0 (a Hurwitz polynomial)", gains.tolist())
    rate_names = top.raw("energy_rates", TOP["energy_rates"].default, "a list of energy rates")
    if (
        not isinstance(rate_names, list)
        or not rate_names
        or any(r not in (TOP["energy_rates"].choices or ()) for r in rate_names)
    ):
        top.fail("energy_rates", "a non-empty list of 'paper' and/or 'sampled'", rate_names)
    rates = [EnergyRate(r) for r in rate_names]
    authority_names = top.raw("authorities", TOP["authorities"].default, "a list of authorities")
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
    position = start.read(START["position"])
    dim = position.shape[0]
    if dim not in (2, 3):
        start.fail("start.position", "2 or 3 coordinates", position.tolist())
    velocity = start.read(START["velocity"], dim)
    velocity = np.zeros(dim) if velocity is None else velocity
    start.finish()

    geometry = tuple(barrier_from(t, dim) for t in top.tables("barriers"))
    checked(top, "barriers", lambda: as_barriers(geometry))
    # The airframe's radius around its centre: the barriers are grown by it.
    vehicle_radius = top.read(TOP["vehicle_radius"])
    radius = 0.0 if vehicle_radius is None else float(vehicle_radius)
    barriers = inflate(geometry, radius)

    device = device_from(top.table("device", optional=True))
    if len(device.workspace_half_m) < dim:
        top.fail(
            "device.workspace_half_m", f"at least {dim} half-extents", list(device.workspace_half_m)
        )
    checked(top, "dt", lambda: device.ticks_per(dt))
    check_start(top, barriers, position)
    operator = operator_from(top.table("operator", optional=True))
    plan_table = top.table("plan")
    assert plan_table is not None
    plan = plan_from(plan_table, dim, device)

    conditions = conditions_from(top.tables("conditions"), rates, authorities)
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

    disturbance = disturbance_from(top.table("disturbance", optional=True), dim)
    channel = channel_from(top.table("channel", optional=True))
    policy = faults_from(top.table("faults", optional=True))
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
