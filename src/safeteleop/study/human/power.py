"""How many participants a study needs: power from simulated participants.

A pool of simulated participants (:class:`~safeteleop.study.human.trial.SimulatedParticipant`,
the people ``study run --input simulated`` stands in for) flies every condition's
measured trials once, in the protocol's conditions, goal and time limit, and answers
the questionnaire. For each study size ``N``, ``replicates`` studies of ``N``
participants are drawn from the pool with replacement, and each metric's **power** is
the share of them whose Friedman test (:mod:`~safeteleop.study.human.analysis`) finds
the conditions different at ``alpha``. Drawing from a fixed pool is a bootstrap of the
simulated population: a pool at least as large as the largest ``N`` keeps a drawn study
from repeating the same few people.

The figure is only as good as the simulated participants: they are a model of the
paper's operator population, not of people, so the table sizes a study under that
model. A pilot's own ``trials.csv`` can be fed to :func:`power_from_rows` instead.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from safeteleop.config.scenario import Scenario
from safeteleop.study.human.analysis import METRICS, TLX, friedman_p, participant_means
from safeteleop.study.human.protocol import Protocol
from safeteleop.study.human.tables import cell
from safeteleop.study.human.tlx import scored
from safeteleop.study.human.trial import SimulatedParticipant, fly_simulated


def simulated_pool(
    protocol: Protocol,
    scenario: Scenario,
    size: int,
    *,
    on_participant: Callable[[int], None] | None = None,
) -> tuple[list[dict[str, str]], list[dict[str, str]]]:
    """Fly a pool of ``size`` simulated participants through every condition.

    Parameters
    ----------
    protocol : Protocol
        Conditions, trials, goal, time limit, seed.
    scenario : Scenario
        The experiment.
    size : int
        Pool size (participants ``S001 …``).
    on_participant : callable, optional
        Called with the number of participants done after each.

    Returns
    -------
    tuple of list
        Rows as ``trials.csv`` and ``responses.csv`` would read (text cells).
    """
    trials: list[dict[str, str]] = []
    responses: list[dict[str, str]] = []
    for n in range(1, size + 1):
        participant = f"S{n:03d}"
        person = SimulatedParticipant.draw(participant, protocol, scenario)
        for position, label in enumerate(protocol.conditions, start=1):
            condition = protocol.condition(scenario, label)
            block = []
            for trial in range(1, protocol.trials + 1):
                metrics = fly_simulated(
                    person, protocol, scenario, condition, (position, trial, False)
                )
                block.append(metrics)
                trials.append(
                    {
                        "participant": participant,
                        "condition": label,
                        "practice": "false",
                        **{m: cell(metrics[m]) for m in METRICS},
                    }
                )
            ratings = scored(person.respond(block, position, scenario.device.peak_force_n))
            responses.append(
                {"participant": participant, "condition": label, TLX: cell(ratings[TLX])}
            )
        if on_participant is not None:
            on_participant(n)
    return trials, responses


def power_from_rows(
    trials: Sequence[dict[str, str]],
    responses: Sequence[dict[str, str]],
    conditions: Sequence[str],
    sizes: Sequence[int],
    *,
    replicates: int = 500,
    alpha: float = 0.05,
    seed: int = 0,
) -> dict[str, Any]:
    """Return each metric's power at each study size, by drawing studies from the rows.

    Parameters
    ----------
    trials, responses : sequence of dict
        A pool's rows (:func:`simulated_pool`, or a pilot's files).
    conditions : sequence of str
        The conditions compared.
    sizes : sequence of int
        Study sizes ``N``.
    replicates : int
        Studies drawn per size.
    alpha : float
        The Friedman test's level.
    seed : int
        Seeds the draws.

    Returns
    -------
    dict
        ``{"sizes": [...], "alpha", "replicates", "pool", "power": {metric: [power per
        size]}}``; a metric no drawn study could test has power 0 at that size.
    """
    rng = np.random.default_rng(seed)
    means = {m: participant_means(trials, m, conditions) for m in METRICS}
    means[TLX] = participant_means(responses, TLX, conditions)
    pool = sorted(set().union(*(set(by) for by in means.values())))
    # Each metric as a (pool, conditions) table, NaN where a participant has no value.
    tables = {
        metric: np.array([[by.get(p, {}).get(c, np.nan) for c in conditions] for p in pool])
        for metric, by in means.items()
    }
    power: dict[str, list[float]] = {m: [] for m in means}
    for size in sizes:
        draws = [rng.choice(len(pool), size=size, replace=True) for _ in range(replicates)]
        for metric, table in tables.items():
            hits = 0
            for draw in draws:
                p = friedman_p(table[draw])
                hits += p is not None and p < alpha
            power[metric].append(hits / replicates)
    return {
        "sizes": list(sizes),
        "alpha": alpha,
        "replicates": replicates,
        "pool": len(pool),
        "power": power,
    }


def power_table(result: dict[str, Any]) -> str:
    """Return the power as a text table: a row per metric, a column per study size."""
    sizes = result["sizes"]
    head = f"{'metric':<18}" + "".join(f"{'N=' + str(n):>8}" for n in sizes)
    rows = [
        f"{metric:<18}" + "".join(f"{p:>8.2f}" for p in powers)
        for metric, powers in result["power"].items()
    ]
    note = (
        f"Friedman at alpha {result['alpha']:g}; {result['replicates']} studies per size "
        f"drawn from {result['pool']} simulated participants."
    )
    return "\n".join([head, *rows, note])
