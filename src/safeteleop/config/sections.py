"""The sections of a scenario file: each read from its table, its keys the schema's.

Each function reads one section of :data:`~safeteleop.config.schema.SCENARIO` (the keys,
their types, defaults and ranges) into the engine's objects, and refuses what does not
describe an experiment with an error that names the file and the field.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safeteleop.config.laws import Condition, law_from, law_values
from safeteleop.config.schema import BARRIER_SHAPES, SCENARIO, section
from safeteleop.config.toml import ScenarioError, Table, checked
from safeteleop.law.authority import Authority
from safeteleop.law.cbf.barriers import (
    Barrier,
    HalfSpace,
    Sphere,
    VerticalCylinder,
    barrier_values,
)
from safeteleop.law.projection.storage import EnergyRate
from safeteleop.law.registry import parameter_names
from safeteleop.loop.channel import ChannelModel
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.faults import FaultPolicy
from safeteleop.loop.operator import IntentionPlan, OperatorModel
from safeteleop.loop.plants import Gust

BARRIERS = section(SCENARIO, "barriers")
DEVICE = section(SCENARIO, "device")
PLAN = section(SCENARIO, "plan")
CONDITIONS = section(SCENARIO, "conditions")
DISTURBANCE = section(SCENARIO, "disturbance")
CHANNEL = section(SCENARIO, "channel")
FAULTS = section(SCENARIO, "faults")


def barrier_from(table: Table, dim: int) -> Barrier:
    """Return the obstacle of a ``[[barriers]]`` table (its keys: :data:`~.schema.SCENARIO`).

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
    kind = table.read(BARRIERS["type"])
    keys = dict(BARRIER_SHAPES)[kind]
    values = [table.read(key, dim) for key in keys]
    shapes = {"half_space": HalfSpace, "sphere": Sphere, "vertical_cylinder": VerticalCylinder}
    barrier: Barrier = checked(table, table.where(keys[0].name), lambda: shapes[kind](*values))
    table.finish()
    return barrier


def conditions_from(
    tables: list[Table], rates: list[EnergyRate], authorities: list[Authority]
) -> tuple[Condition, ...]:
    """Return the conditions of the ``[[conditions]]``, each law under each of ``authorities``.

    A law with an ``energy_rate`` flies each of ``rates``; a table that names its own
    ``authority`` is flown once, under it. Labels must be unique.

    Parameters
    ----------
    tables : list of Table
        The ``[[conditions]]`` tables.
    rates : list of EnergyRate
        The scenario's ``energy_rates``.
    authorities : list of Authority
        The scenario's ``authorities``.

    Returns
    -------
    tuple of Condition
        The conditions, every authority's in turn.
    """
    expanded: list[Condition] = []
    for turn, who in enumerate(authorities):
        for table in tables:
            method, (values,) = law_values(table)
            label = table.read(CONDITIONS["label"])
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
    options = {key.name: table.read(key) for key in CHANNEL.keys if table.has(key.name)}
    table.finish()
    return checked(table, table.path, lambda: ChannelModel(**options))


def device_from(table: Table | None) -> DeviceProfile:
    """Return the haptic device of a ``[device]`` table (None: the Touch).

    Parameters
    ----------
    table : Table or None
        The table.

    Returns
    -------
    DeviceProfile
        The device.
    """
    if table is None:
        return DeviceProfile()
    overrides: dict[str, Any] = table.bounded_fields(DeviceProfile)
    for key in DEVICE.keys:
        if table.has(key.name):
            value = table.read(key)
            overrides[key.name] = tuple(value) if key.kind == "vector" else value
    table.finish()
    device: DeviceProfile = checked(table, "device", lambda: DeviceProfile(**overrides))
    return device


def operator_from(table: Table | None) -> OperatorModel:
    """Return the simulated person of an ``[operator]`` table (None: the paper's hand)."""
    if table is None:
        return OperatorModel()
    fields = table.bounded_fields(OperatorModel)
    table.finish()
    return OperatorModel(**fields)


def plan_from(table: Table, dim: int, device: DeviceProfile) -> IntentionPlan:
    """Return the intention of the ``[plan]`` table: keyframes of velocity or displacement.

    Parameters
    ----------
    table : Table
        The table.
    dim : int
        Position dimension m.
    device : DeviceProfile
        The device whose inverse map turns velocities into displacements.

    Returns
    -------
    IntentionPlan
        The plan.
    """
    times = table.read(PLAN["times"])
    has_velocity = table.has("velocity")
    if has_velocity == table.has("displacement_m"):
        table.fail(
            "plan",
            "exactly one of 'velocity' (m/s) or 'displacement_m' (m)",
            sorted(k for k in table.data if k != "times"),
        )
    key = "velocity" if has_velocity else "displacement_m"
    keyframes = table.matrix(key, dim, times.shape[0])
    table.finish()
    plan: IntentionPlan
    if has_velocity:
        plan = checked(
            table, "plan.times", lambda: IntentionPlan.from_velocity(times, keyframes, device)
        )
    else:
        plan = checked(table, "plan.times", lambda: IntentionPlan(times, keyframes))
    return plan


def disturbance_from(table: Table | None, dim: int) -> Gust | None:
    """Return the wind gust of a ``[disturbance]`` table (None: none)."""
    if table is None:
        return None
    table.read(DISTURBANCE["type"])
    start_s = table.read(DISTURBANCE["start_s"])
    length = table.read(DISTURBANCE["duration_s"])
    acceleration = table.read(DISTURBANCE["acceleration"], dim)
    table.finish()
    return Gust(start_s, length, tuple(acceleration))


def faults_from(table: Table | None) -> FaultPolicy:
    """Return the watchdogs of a ``[faults]`` table (None: the defaults)."""
    if table is None:
        return FaultPolicy()
    options: dict[str, Any] = dict(table.bounded_fields(FaultPolicy))
    if table.has("rearm"):
        options["rearm"] = table.read(FAULTS["rearm"])
    table.finish()
    return FaultPolicy(**options)
