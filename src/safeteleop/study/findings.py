"""The report's findings: the paper's claims under the protocol, both authorities, C1–C4, the probe.

Each function returns the lines of one section of ``report.md``
(:func:`~safeteleop.study.report.write_report`): the claims read against the protocol
(:func:`claims_report`), operator against shared authority (:func:`authority_report`),
the characteristics per law (:func:`characteristics_report`) and the responses to the
stability probe's push against theory (:func:`probe_report`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.sweep import SweepConfig
from safeteleop.law.projection.l2_gain import l2_holds
from safeteleop.law.registry import law_type
from safeteleop.study.tables import CHARACTERISTICS, markdown_table, summarise, where

#: The probe's verdicts are compared with the linear model for runs this far (relative)
#: from their boundary: a short probe cannot resolve a loop closer to it.
AGREEMENT_BAND = 0.1


def claims_report(columns: dict[str, np.ndarray], base: np.ndarray) -> list[str]:
    """Return what the paper's claims look like under this sweep's protocol, in numbers.

    The L2 inequality per energy rate; inside the small-gain condition, the bounded and
    (with a probe) lasting shares of the guaranteed laws; the collisions per authority;
    the characteristics of the paper's law against the raw force.
    """
    lines = ["## The paper's claims under this protocol", ""]
    number = columns["small_gain_number"]
    methods = sorted(set(columns["method"].tolist()))
    guaranteed = np.isin(columns["method"], [m for m in methods if law_type(m).projected])
    l2 = columns["method"] == "l2"
    held = l2_holds(columns["margin"], columns["bound"])
    debt = columns["max_debt"] > 0 if "max_debt" in columns else np.zeros_like(held)
    for rate in ("sampled", "paper"):
        group = l2 & (columns["energy_rate"] == rate) & ~debt
        if group.any():
            lines.append(
                f'- **The L2 inequality**, `energy_rate="{rate}"`: violated beyond '
                f"rounding in {int((~held[group]).sum()):,} of {int(group.sum()):,} L2 "
                "runs"
                + (
                    " (runs whose tank went into debt, shared autonomy only, counted apart)"
                    if debt.any()
                    else ""
                )
                + "."
            )
    inside = base & guaranteed & (number < 1.0)
    if inside.any():
        bounded = columns["bounded"][inside].mean()
        text = (
            f"- **Inside the small-gain condition** (`c_F·γ_h/k < 1`, {int(inside.sum()):,} "
            f"runs of the projected laws on the base scene): {bounded:.2%} bounded"
        )
        if "lasting" in columns:
            lasting = inside & columns["lasting"]
            text += f"; the response to the push lasted in {lasting.sum() / inside.sum():.2%}" + (
                f", at small-gain numbers {np.quantile(number[lasting], 0.25):.2f}–"
                f"{np.quantile(number[lasting], 0.75):.2f} (quartiles): the screening's "
                "false alarms, not instabilities (inside the condition every loop is stable "
                "in the exact linear model; the few seconds after the push resolve only fast "
                "decays; `safeteleop stability --hand …` probes any of these hands for "
                "100 s, docs/stability.md)"
                if lasting.any()
                else ""
            )
        lines.append(text + ".")
        beyond = base & guaranteed & (number >= 1.0)
        if beyond.any() and "lasting" in columns:
            lines.append(
                f"- **Beyond it** ({int(beyond.sum()):,} runs): "
                f"{columns['bounded'][beyond].mean():.1%} bounded, responses lasting "
                f"in {columns['lasting'][beyond].mean():.1%}: the condition is "
                "sufficient, and for a held push nearly necessary (per-law critical "
                "numbers below)."
            )
    if "authority" in columns:
        for who in ("operator", "shared"):
            group = base & guaranteed & (columns["authority"] == who)
            if group.any():
                lines.append(
                    f"- **Collisions of the airframe**, projected laws, {who} "
                    f"authority: {columns['collided'][group].mean():.1%} of "
                    f"{int(group.sum()):,} runs."
                )
    if "c1" in columns:
        for label in ("L2 k=1 E_max=0", "raw CBF"):
            group = base & (columns["condition"] == label)
            if group.any():
                shares = ", ".join(
                    f"{name.upper()} {columns[name][group].mean():.0%}"
                    for name in ("c1", "c2", "c3", "c4")
                )
                lines.append(f"- **C1–C4**, {label}, share of runs passing: {shares}.")
    return lines + [""]


def _base_label(label: str) -> str:
    return label[: -len(" shared")] if label.endswith(" shared") else label


def authority_report(columns: dict[str, np.ndarray]) -> list[str]:
    """Return the section that sets shared autonomy beside the person in authority.

    Per scene, profile, law and authority: collisions of the airframe, the bounded share
    and the lasting share of the probe's responses inside the small-gain condition, the L2
    inequality's violations (all runs, and the runs whose tank never went into debt, where
    the derivation guarantees it), the person's effort ``∫‖F‖²dt``, the CBF's override
    ``∫‖u_uav − u_ref‖²dt``, the time to reach the obstacle flown towards, and the share of
    runs whose L2 ball was ever empty (a debt).
    """
    rows = []
    number = columns["small_gain_number"]
    keys = sorted(
        {
            (
                str(columns["scene"][i]),
                str(columns["profile"][i]),
                _base_label(str(columns["condition"][i])),
            )
            for i in range(len(columns["condition"]))
        }
    )
    inside_condition = number < 1.0
    for scene, profile, label in keys:
        for who in ("operator", "shared"):
            group = where(
                columns,
                scene=scene,
                profile=profile,
                authority=who,
                condition=label if who == "operator" else f"{label} shared",
            )
            if not group.any():
                continue
            guaranteed = law_type(str(columns["method"][group][0])).projected
            held = l2_holds(columns["margin"][group], columns["bound"][group])
            debt = columns["max_debt"][group] > 0.0
            inside = group & inside_condition
            reached = columns["time_to_goal_s"][group]
            cells: dict[str, Any] = {
                "scene": scene,
                "profile": profile,
                "law": label,
                "authority": who,
                "runs": int(group.sum()),
                "collided": float(columns["collided"][group].mean()),
                "bounded, < 1": (
                    f"{columns['bounded'][inside].mean():.1%}"
                    if guaranteed and inside.any()
                    else "—"
                ),
                "lasting, < 1": (
                    f"{columns['lasting'][inside].mean():.1%}"
                    if guaranteed and inside.any() and "lasting" in columns
                    else "—"
                ),
                "violated": float((~held).mean()),
                "violated without debt": (f"{(~held & ~debt).mean():.2%}" if guaranteed else "—"),
                "debt": f"{debt.mean():.1%}" if guaranteed else "—",
                "median ∫F²dt": float(np.median(columns["force_energy"][group])),
                "median override": float(np.median(columns["override_energy"][group])),
                "median time to goal s": (
                    float(np.nanmedian(reached)) if np.isfinite(reached).any() else "never"
                ),
            }
            rows.append(cells)
    names = (
        "scene",
        "profile",
        "law",
        "authority",
        "runs",
        "collided",
        "bounded, < 1",
        "lasting, < 1",
        "violated",
        "violated without debt",
        "debt",
        "median ∫F²dt",
        "median override",
        "median time to goal s",
    )
    return [
        "## Who flies the UAV: the person, or shared autonomy",
        "",
        "Every law flown by the same operators under both authorities: the person flies "
        "the UAV (*operator*, the paper: the CBF only makes the cue) or the UAV flies the "
        "CBF-filtered command (*shared*, haptic shared autonomy, "
        "docs/theory/shared_autonomy.md), with the L2 ball and the tank balanced along "
        "that loop. *Collided*: the airframe entered an obstacle. *Bounded, < 1* and "
        "*lasting, < 1*: over the runs inside the small-gain condition "
        "c_F·γ_h/k < 1 (the probe's criterion above). *Violated*: the L2 inequality "
        "beyond rounding, over all runs; *without debt*: over the runs whose L2 ball was "
        "never empty (the tank never in debt), where the derivation guarantees the "
        "inequality (with the sampled rate; the paper's rate is not exact on the "
        "sampled loop). *Debt*: runs whose ball was empty at some step. *Override*: "
        "∫‖u_uav − u_ref‖²dt, how much the CBF changed the person's command, "
        "(m/s²)² s. *Time to goal*: until the airframe was within 0.5 m of an obstacle "
        "(the median over the runs that got there).",
        "",
        markdown_table(rows, names),
        "",
        *_authority_costs(columns),
    ]


def _authority_costs(columns: dict[str, np.ndarray]) -> list[str]:
    """Return where shared autonomy is worse than the person in authority, in numbers."""
    held = columns["profile"] == "held_push"
    l2 = (columns["method"] == "l2") & (columns["energy_rate"] == "sampled") & held
    operator, shared = (
        l2 & (columns["authority"] == "operator"),
        l2 & (columns["authority"] == "shared"),
    )
    if not (operator.any() and shared.any()):
        return []

    def median(name: str, group: np.ndarray) -> float:
        return float(np.nanmedian(columns[name][group]))

    inside = columns["small_gain_number"] < 1.0
    lasting = (
        "lasting" in columns
        and f" The probe's responses last just inside the condition in "
        f"{columns['lasting'][shared & inside].mean():.2%} of the shared runs against "
        f"{columns['lasting'][operator & inside].mean():.2%} with the person in "
        "authority: held at the wall the force follows x2d/k without the operator "
        "loop's average of two periods, so the loop's own boundary is nearer 1 (1.019 "
        "against 1.060 for the paper's hand, docs/theory/shared_autonomy.md §6)."
    ) or ""
    return [
        "**Where shared autonomy is worse.** In held pushes (sampled-rate L2 laws, both "
        f"scenes) the person feels more: median ∫‖F‖²dt {median('force_energy', shared):.3g} "
        f"against {median('force_energy', operator):.3g}, since the filter holds the UAV "
        "at the wall and the force stays at x2d/k for as long as they push, where with "
        "full authority it falls once the UAV is past the wall; the UAV no longer flies "
        f"their command (median override {median('override_energy', shared):.3g} "
        "(m/s²)² s); it reaches the obstacle later (median "
        f"{median('time_to_goal_s', shared):.3g} s against "
        f"{median('time_to_goal_s', operator):.3g} s) because it is slowed before it."
        + lasting
        + " With the paper's continuous rate the inequality is not guaranteed on "
        "the sampled loop under either authority, and under shared autonomy it is "
        "violated more often (the filter's corrections are large steps).",
        "",
    ]


def characteristics_report(columns: dict[str, np.ndarray], base: np.ndarray) -> list[str]:
    """Return the section of the paper's characteristics: the share of runs passing each.

    Per profile and law, over the base scene, the share of runs whose log passes C1, C2,
    C3 and C4 (:mod:`safeteleop.study.characteristics`, the checks of ``reproduce``, run
    on every run of the batch) and all four.
    """
    rows = []
    for row in summarise(columns, ("profile", "condition"), base):
        group = where(columns, base, profile=row["profile"], condition=row["condition"])
        cells = {
            title: float(columns[name][group].mean()) for name, title in CHARACTERISTICS.items()
        }
        every = columns["c1"] & columns["c2"] & columns["c3"] & columns["c4"]
        rows.append({**row, **cells, "all four": float(every[group].mean())})
    return [
        "## The paper's characteristics C1–C4, run by run",
        "",
        "The share of runs whose log passes each characteristic as the paper states it "
        "(`safeteleop.study.characteristics`, the checks `reproduce` prints, on every "
        "run): **C1** no force where the CBF asks for none and none while stationary with "
        "a zero command; **C2** |F| grows with closeness −h and with approach speed −ḣ "
        "(Spearman ρ > 0 at the 5 % level, each, over the warned samples in front of the "
        "obstacles), along F_ref, "
        "and no force while moving away; **C3** the L2 inequality (up to rounding); "
        "**C4** a law with the trajectory bound, C3 holding, rendering more than the "
        "static ‖x2d‖/k at some sample (memory). A run with under three such samples passes "
        "C2's growth tests vacuously; *C2 closeness* and *C2 speed* are the shares "
        "passing each growth test alone. Each column can fail: the raw force fails C3, a "
        "static saturation C4, passivity C1; a marginal rank correlation over a random "
        "operator's flight also mixes fast approaches far away with slow ones near.",
        "",
        markdown_table(
            rows, ("profile", "condition", "runs", *CHARACTERISTICS.values(), "all four")
        ),
        "",
    ]


def probe_report(
    config: SweepConfig, columns: dict[str, np.ndarray], base: np.ndarray, out: Path
) -> list[str]:
    """Return the ``[probe]`` section: lasting responses to a push, by small-gain number.

    Per profile and guaranteed law: the share of runs whose response to the push lasts,
    below the small-gain theorem's 1, between 1 and the run's own linearised boundary
    (:func:`~safeteleop.study.linear.linear_boundaries`, the exact linear model) and
    beyond it; the share of verdicts that agree with the model away from the boundary;
    the measured critical ratio (where half the responses last, in units of each run's
    own boundary, with a bootstrap interval) beside the hands' median linear boundary;
    and the median empirical gain of the runs inside the condition. Runs whose airframe
    went into an obstacle (in either flight) are counted apart.
    """
    from safeteleop.study.figures import plot_probe

    assert config.probe is not None
    figure = out / "probe.png"
    plot_probe(columns, base, figure)
    probe = config.probe
    number, boundary = columns["small_gain_number"], columns["linear_boundary"]
    rows = []
    rng = np.random.default_rng(0)
    for profile in config.profiles:
        for condition in config.conditions:
            group = where(columns, base, profile=profile, condition=condition.label)
            if not group.any() or not condition.law.projected:
                continue
            lasting = columns["lasting"]
            cells: dict[str, Any] = {
                "profile": profile,
                "condition": condition.label,
                "runs": int(group.sum()),
                "collided": float(columns["probe_collided"][group].mean()),
            }
            for name, band in (
                ("lasting, < 1", number < 1.0),
                ("lasting, 1 to the linear boundary", (number >= 1.0) & (number < boundary)),
                ("lasting, beyond it", number >= boundary),
            ):
                inside = group & band
                cells[name] = (
                    f"{lasting[inside].mean():.1%} of {int(inside.sum())}" if inside.any() else "—"
                )
            ratio = number / boundary
            away = group & (np.abs(ratio - 1.0) > AGREEMENT_BAND)
            cells["agrees with the model, ±10 % away"] = (
                f"{(lasting[away] == (ratio[away] >= 1.0)).mean():.1%}" if away.any() else "—"
            )
            estimate, low, high = crossing_interval(ratio[group], lasting[group], rng, 200)
            cells["measured critical ratio"] = (
                f"{estimate:.2f} ({low:.2f}–{high:.2f})" if np.isfinite(estimate) else "none"
            )
            cells["median linear boundary"] = f"{np.median(boundary[group]):.2f}"
            inside = group & (number < 1.0)
            cells["median gain, < 1"] = (
                f"{np.median(columns['empirical_gain'][inside]):.2f}" if inside.any() else "—"
            )
            rows.append(cells)
    names = (
        "profile",
        "condition",
        "runs",
        "lasting, < 1",
        "lasting, 1 to the linear boundary",
        "lasting, beyond it",
        "agrees with the model, ±10 % away",
        "measured critical ratio",
        "median linear boundary",
        "median gain, < 1",
        "collided",
    )
    return [
        "## Responses to a push: the stability probe",
        "",
        "Every run is flown twice, the same in all but a push on the stylus "
        f"({probe.force_n:g} N half-sine away from the obstacle, {probe.start_s:g}–"
        f"{probe.start_s + probe.duration_s:g} s); the difference of the two flights' "
        "commands is the loop's response to the push. It *lasts* when the envelope of the "
        "response or of either flight's command does not decay: the slope of log RMS "
        f"over {probe.window_s:g} s windows, fitted over the late half of the flight after "
        "the push, is at least −0.005/s (`stability_probe`; a limit cycle has slope ≈ 0). "
        "The verdict resolves rates of about 0.25 / (the fitted span): these flights "
        f"leave {max(config.duration - probe.start_s - probe.duration_s, 0.0):g} s after "
        "the push, so near the boundary it is a screening, not a measurement — "
        "`safeteleop stability` and `python -m safeteleop.study.stability` fly 100 s "
        "after the push, where the verdict matches the exact linear model outside a "
        "0.2–0.3 % band (docs/stability.md). "
        "The *empirical gain* is √(response energy / push energy), (m/s)/N. The small-gain "
        "theorem guarantees stability below 1; each run's *linear boundary* is its hand's "
        "critical number in the exact linear model of the saturated push "
        "(`safeteleop.study.linear`). *Agrees*: the verdict is the model's (lasting iff "
        "the number is past the boundary) for the runs more than 10 % from it. The "
        "*measured critical ratio* is where half the responses last, in units of each "
        "run's own boundary (1: the probe agrees with the model; 95 % bootstrap interval; "
        "none: fewer than half last anywhere). The probe tests stability only where the "
        "loop is closed when pushed: in a held push the L2 force is saturated, in "
        "approaches and retreats the loop is mostly open (no force) and every response "
        "dies out. *Collided*: either flight's airframe entered an obstacle (on the point "
        "plant the saturated push is reached behind the wall: the person keeps authority).",
        "",
        f"![lasting responses against the small-gain number]({figure.name})",
        "",
        markdown_table(rows, names),
        "",
    ]


def half_crossing(numbers: np.ndarray, lasting: np.ndarray, width: int) -> float:
    """Return the smallest number where the running share of lasting responses is 1/2."""
    order = np.argsort(numbers)
    share = np.convolve(lasting[order].astype(float), np.ones(width) / width, mode="same")
    above = np.flatnonzero(share >= 0.5)
    return float(numbers[order][above[0]]) if above.size else float("nan")


def crossing_interval(
    numbers: np.ndarray, lasting: np.ndarray, rng: np.random.Generator, resamples: int
) -> tuple[float, float, float]:
    """Return :func:`half_crossing` and its 95 % bootstrap interval (NaN where none)."""
    size = numbers.shape[0]
    width = max(5, size // 20) | 1  # a running share of 5 % of the runs, odd
    estimate = half_crossing(numbers, lasting, width)
    boot = np.array(
        [
            half_crossing(numbers[pick], lasting[pick], width)
            for pick in (rng.integers(0, size, size) for _ in range(resamples))
        ]
    )
    if not np.isfinite(boot).any():
        return estimate, float("nan"), float("nan")
    low, high = np.nanpercentile(boot, [2.5, 97.5])
    return estimate, float(low), float(high)
