"""Reproduce the paper's experiment (§IV): every condition, two evaluations, checks, figures.

- **Closed loop**: each condition is flown by the simulated operator with its own
  force rendered.
- **Shadow**: one flight, rendering the scenario's ``shadow.render`` condition;
  every condition is then evaluated on that same recorded trajectory (the
  paper's Fig. 4b compares the methods this way).

Writes ``metrics.json``, ``states.png`` (Fig. 4a), ``forces.png`` (Fig. 4b),
``closed_loop.png`` and one MCAP log per condition and evaluation under ``logs/``. A
scenario whose conditions fly under both authorities (the shipped one) also gets one
shadow flight per authority, ``forces_shared.png``, ``closed_loop_shared.png`` and
``authority.png`` (the shadow condition's law flown under each).
"""

from __future__ import annotations

import dataclasses
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.laws import Condition
from safeteleop.config.scenario import Scenario
from safeteleop.io.foxglove import FoxgloveScene, jpeg
from safeteleop.io.recording.schemas import strict_json
from safeteleop.io.recording.writer import McapRecorder
from safeteleop.law.authority import Authority
from safeteleop.law.cbf.barriers import barrier_values
from safeteleop.law.registry import LAWS
from safeteleop.loop.operator import small_gain_number
from safeteleop.loop.plants import PLANTS, Plant
from safeteleop.loop.simulation import SimulationResult, shadow_forces
from safeteleop.study import characteristics as checks
from safeteleop.study.figures import (
    plot_authority,
    plot_closed_loop,
    plot_forces,
    plot_plants,
    plot_states,
)

Progress = Callable[[str], None]


def slug(label: str) -> str:
    """Return a file-name form of a condition label (``"L2 k=1 E_max=0.05"`` → ``l2_k1_e_max0p05``).

    Parameters
    ----------
    label : str
        The label.

    Returns
    -------
    str
        Lower-case letters, digits and underscores.
    """
    text = label.lower().replace(".", "p").replace("=", "")
    return re.sub(r"[^a-z0-9]+", "_", text).strip("_")


def log_names(labels: Sequence[str], taken: Sequence[str] = ("flight",)) -> dict[str, str]:
    """Return a distinct log file stem for every label: its :func:`slug`, made unique.

    Labels that differ only in case or punctuation (``"A B"`` and ``"a-b"``) share a slug;
    the second one met gets ``_2`` (then ``_3``, ...), so no log overwrites another. Each
    log's metadata keeps the label itself.

    Parameters
    ----------
    labels : sequence of str
        Distinct condition labels, in the scenario's order.
    taken : sequence of str
        Stems already used in the folder (the shadow flight's ``flight``).

    Returns
    -------
    dict of str to str
        ``{label: stem}``.
    """
    used = set(taken)
    names: dict[str, str] = {}
    for label in labels:
        stem = base = slug(label) or "condition"
        copy = 1
        while stem in used:
            copy += 1
            stem = f"{base}_{copy}"
        used.add(stem)
        names[label] = stem
    return names


def condition_metrics(
    run: SimulationResult, condition: Condition, scenario: Scenario, gamma_h: float
) -> dict[str, Any]:
    """Return the metrics of one evaluated condition (see ``metrics.json`` in the README).

    Parameters
    ----------
    run : SimulationResult
        The evaluated log.
    condition : Condition
        Its force law.
    scenario : Scenario
        The experiment.
    gamma_h : float
        The operator's L2 gain, (m/s)/N.

    Returns
    -------
    dict
        JSON-ready metrics.
    """
    law = condition.law
    k_v = law.storage_scale(scenario.dt)
    inequality = checks.l2_inequality(run, law.k, k_v, law.E0)
    characteristics = checks.check_all(run, law, scenario.barriers)
    heights = barrier_values(scenario.barriers, run.servo_p)
    error = run.F - run.F_ref
    command = run.command if run.command.size else run.x2d
    override = command - run.x2d
    return {
        **condition.as_dict(),
        "k_v": k_v,
        "override_energy": float(np.sum(override * override) / run.dt),
        "max_debt": float(max(0.0, -np.min(run.energy))) if run.energy.size else 0.0,
        "max_force": float(np.max(np.linalg.norm(run.F, axis=1))),
        "max_reference_force": float(np.max(np.linalg.norm(run.F_ref, axis=1))),
        "max_device_force_n": float(
            np.max(np.linalg.norm(scenario.device.device_force(run.F), axis=1))
        ),
        **inequality,
        "bound_k": law.k,
        "guaranteed": law.guaranteed,
        **{name: check.as_dict() for name, check in characteristics.items()},
        "min_distance_m": float(np.min(heights)),
        "contact_ticks": int(np.count_nonzero(run.servo_contact)),
        "collided": bool(np.any(heights < 0.0) or np.any(run.servo_contact)),
        "rms_force_error": float(np.sqrt(np.mean(np.sum(error * error, axis=1)))),
        "faults": run.faults,
        "paused_fraction": float(1.0 - np.mean(run.enabled)) if run.enabled.size else 0.0,
        "channel_packets": run.channel,
        "small_gain": (
            float(small_gain_number(scenario.device.force_scale, gamma_h, law.k))
            if law.projected
            else None
        ),
    }


def characteristics_table(scenario: Scenario, gamma_h: float) -> dict[str, dict[str, Any]]:
    """Return C1–C4 of every law of the registry at its defaults, flown in closed loop.

    The scenario's own conditions are in ``closed_loop``; this table adds the related-work
    baselines (saturation, risk field, time to collision, passivity with a tank), each
    flown by the same operator on the double integrator, so that which law passes which
    characteristic is read in one place.

    Returns
    -------
    dict
        ``{label: {"C1": {"pass", "reason"}, ..., "guaranteed": bool}}``.
    """
    table = {}
    for law_class in LAWS.values():
        condition = Condition.of(law_class())
        run = scenario.simulate(condition.law, scenario.plant("point"))
        row = condition_metrics(run, condition, scenario, gamma_h)
        table[condition.label] = {
            "guaranteed": row["guaranteed"],
            **{name: row[name] for name in ("C1", "C2", "C3", "C4")},
        }
    return table


ServoHook = Callable[[float, np.ndarray, np.ndarray, bool], None]


def _fly(
    scenario: Scenario,
    condition: Condition,
    plant: Plant,
    path: Path | None,
    kind: str,
    plant_name: str,
    on_servo: ServoHook | None = None,
    on_recorder: Callable[[McapRecorder], None] | None = None,
) -> SimulationResult:
    if path is None:
        return scenario.simulate(condition.law, plant)
    metadata = {
        "scenario": scenario.name,
        "condition": condition.label,
        "evaluation": kind,
        "E_max": str(getattr(condition.law, "E_max", 0.0)),
        "plant": plant_name,
        "dt": str(scenario.dt),
        "duration": str(scenario.duration),
        "channel": scenario.channel.describe(),
    }
    with McapRecorder(path, metadata, scene=foxglove_scene(scenario)) as recorder:
        if on_recorder is not None:
            on_recorder(recorder)

        def servo(t: float, d: np.ndarray, force: np.ndarray, contact: bool) -> None:
            recorder.servo(t, d, force, contact)
            if on_servo is not None:
                on_servo(t, d, force, contact)

        run = scenario.simulate(
            condition.law,
            plant,
            on_control=recorder.control,
            on_servo=servo,
            on_fault=recorder.fault,
        )
        recorder.summary["channel"] = run.channel
        return run


def foxglove_scene(scenario: Scenario) -> FoxgloveScene:
    """Return the Foxglove view of ``scenario``: its obstacles and its airframe."""
    return FoxgloveScene(scenario.geometry, scenario.airframe_radius)


def _film(
    scenario: Scenario,
    condition: Condition,
    plant: Plant,
    path: Path,
    kind: str,
    video_path: Path,
    fps: float = 15.0,
) -> SimulationResult:
    """Fly like :func:`_fly` while filming the first-person camera at ``fps``."""
    from safeteleop.io.video import VideoWriter
    from safeteleop.loop.quadrotor import MujocoQuadrotor

    assert isinstance(plant, MujocoQuadrotor)
    every = max(1, round(scenario.device.servo_rate_hz / fps))
    ticks = [0]
    log: list[McapRecorder] = []
    with VideoWriter(video_path, fps, plant.camera_size) as writer:

        def frame(t: float, d: np.ndarray, force: np.ndarray, contact: bool) -> None:
            if ticks[0] % every == 0:
                rgb = plant.render("fpv")
                writer.add(rgb)
                if log:  # the same frame in the log, for Foxglove's image panel
                    log[0].image(t, jpeg(rgb))
            ticks[0] += 1

        try:
            return _fly(
                scenario,
                condition,
                plant,
                path,
                kind,
                "mujoco",
                on_servo=frame,
                on_recorder=log.append,
            )
        finally:
            plant.close()


def reproduce(
    scenario: Scenario,
    out: Path,
    plant: str = "point",
    video: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run both evaluations of every condition; write metrics, figures and logs to ``out``.

    Parameters
    ----------
    scenario : Scenario
        The experiment.
    out : pathlib.Path
        Output folder (created).
    plant : {"point", "mujoco"}
        The double integrator (the paper's model) or the MuJoCo quadrotor. With
        ``mujoco`` a comparison with the double integrator is added
        (``plant_comparison.png`` and ``metrics["plant_comparison"]``).
    video : bool
        With ``mujoco``: write the shadow flight's first-person view to
        ``video/shadow_fpv.mp4``.
    progress : callable, optional
        Called with a description after each unit of work (for a progress bar).

    Returns
    -------
    dict
        The contents of ``metrics.json``.
    """
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {list(PLANTS)}, got {plant!r}")
    if video and plant != "mujoco":
        raise ValueError("video needs plant='mujoco' (the camera is on the MuJoCo quadrotor)")
    report = progress or (lambda _: None)
    # Every barrier grown by the airframe (the file's vehicle_radius, else the plant's:
    # 0 for the double integrator, the rotor tips for MuJoCo): h >= 0 means it is clear.
    scenario = scenario.for_plant(plant)
    gamma_h = scenario.operator.l2_gain(scenario.device)

    names = log_names([condition.label for condition in scenario.conditions])
    closed: dict[str, SimulationResult] = {}
    for condition in scenario.conditions:
        path = out / "logs" / "closed_loop" / f"{names[condition.label]}.mcap"
        closed[condition.label] = _fly(
            scenario, condition, scenario.plant(plant), path, "closed_loop", plant
        )
        report(f"closed loop: {condition.label}")

    # One shadow flight per authority, rendering the shadow condition's law under it; the
    # conditions of that authority are evaluated on it (the CBF filter the UAV flies with
    # shared autonomy is the same for every law: only the person's reaction differs).
    flights: dict[Authority, SimulationResult] = {}
    shadow: dict[str, SimulationResult] = {}
    for who in scenario.authorities:
        shown = scenario.condition(scenario.shadow_label(who))
        stem = "flight" if who is scenario.authorities[0] else f"flight_{who.value}"
        flight_path = out / "logs" / "shadow" / f"{stem}.mcap"
        flight_kind = f"shadow flight rendering {shown.label}"
        if video and who is scenario.authorities[0]:
            flight = _film(
                scenario,
                shown,
                scenario.plant(plant),
                flight_path,
                flight_kind,
                out / "video" / "shadow_fpv.mp4",
            )
        else:
            flight = _fly(scenario, shown, scenario.plant(plant), flight_path, flight_kind, plant)
        flights[who] = flight
        report(f"shadow flight ({shown.label} rendered)")
        for condition in scenario.conditions:
            if condition.law.authority is not who:
                continue
            generator = condition.law.create(
                scenario.barriers,
                scenario.dt,
                scenario.K,
                command_limit=scenario.device.max_command_speed(scenario.dim),
            )
            path = out / "logs" / "shadow" / f"{names[condition.label]}.mcap"
            with McapRecorder(
                path,
                {"scenario": scenario.name, "condition": condition.label, "evaluation": "shadow"},
                scene=foxglove_scene(scenario),
            ) as recorder:
                shadow[condition.label] = shadow_forces(
                    generator, flight, on_control=recorder.control
                )
        report(f"shadow evaluation of every {who.value} condition")

    first = scenario.authorities[0]
    flight = flights[first]
    rendered = scenario.condition(scenario.shadow_label(first))
    title = f"{scenario.name}: shadow flight rendering {rendered.label}"
    plot_states(flight, scenario.barriers, out / "states.png", title)
    for who in scenario.authorities:
        suffix = "" if who is first else f"_{who.value}"
        mine = [c.label for c in scenario.conditions if c.law.authority is who]
        shared = "" if who is Authority.OPERATOR else " (shared autonomy)"
        for plot, name, runs, caption in (
            (plot_forces, "forces", shadow, "F_ref and F of every method on one flight"),
            (plot_closed_loop, "closed_loop", closed, "each method flown with its own force"),
        ):
            plot(
                {label: runs[label] for label in mine},
                scenario.barriers,
                out / f"{name}{suffix}.png",
                f"{scenario.name}: {caption}{shared}",
            )
    if len(scenario.authorities) > 1:
        twins = {
            scenario.shadow_label(who): closed[scenario.shadow_label(who)]
            for who in scenario.authorities
        }
        plot_authority(
            twins,
            scenario.barriers,
            out / "authority.png",
            f"{scenario.name}: {rendered.label} with the person in authority "
            "and with shared autonomy",
        )
    comparison = None
    if plant == "mujoco":
        point = _fly(scenario, rendered, scenario.plant("point"), None, "comparison", "point")
        plot_plants(
            {"double integrator": point, "MuJoCo quadrotor": closed[rendered.label]},
            scenario.barriers,
            out / "plant_comparison.png",
            f"{scenario.name}: {rendered.label} flown on both plants",
        )
        comparison = {
            "condition": rendered.label,
            "point": condition_metrics(point, rendered, scenario, gamma_h),
            "mujoco": condition_metrics(closed[rendered.label], rendered, scenario, gamma_h),
        }
    report("figures")

    metrics: dict[str, Any] = {
        "plant": plant,
        "scenario": {
            "name": scenario.name,
            "source": str(scenario.source),
            "dt": scenario.dt,
            "duration": scenario.duration,
            "K": list(scenario.K),
            "shadow_render": rendered.label,
            "authorities": [who.value for who in scenario.authorities],
            "airframe_radius_m": scenario.airframe_radius,
            "channel": scenario.channel.describe(),
            "faults": dataclasses.asdict(scenario.faults),
        },
        "operator": {
            "mass_kg": scenario.operator.mass_kg,
            "damping_ns_per_m": scenario.operator.damping_ns_per_m,
            "stiffness_n_per_m": scenario.operator.stiffness_n_per_m,
            "reaction_gain_m_per_n": scenario.operator.reaction_gain_m_per_n,
            "reaction_delay_s": scenario.operator.reaction_delay_s,
            "gamma_h": gamma_h,
            "gamma_h_units": "(m/s)/N, device force to commanded velocity",
        },
        "device": {
            "force_scale": scenario.device.force_scale,
            "peak_force_n": scenario.device.peak_force_n,
            "continuous_force_n": scenario.device.continuous_force_n,
            "force_rate_n_per_s": scenario.device.force_rate_n_per_s,
            "force_ramp_s": scenario.device.force_ramp_s,
            "velocity_gain": scenario.device.velocity_gain,
            "dead_zone_m": scenario.device.dead_zone_m,
        },
        "closed_loop": {
            label: condition_metrics(run, scenario.condition(label), scenario, gamma_h)
            for label, run in closed.items()
        },
        "shadow": {
            label: condition_metrics(run, scenario.condition(label), scenario, gamma_h)
            for label, run in shadow.items()
        },
    }
    if comparison is not None:
        metrics["plant_comparison"] = comparison
    metrics["characteristics"] = characteristics_table(scenario, gamma_h)
    metrics["runtime_s"] = time.perf_counter() - started
    (out / "metrics.json").write_text(strict_json(metrics, indent=2) + "\n")
    return metrics
