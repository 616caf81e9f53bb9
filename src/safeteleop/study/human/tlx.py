"""NASA-TLX: the workload questionnaire after each condition's block.

Six subscales (Hart & Staveland 1988), each rated 0–100 in steps of 5: mental, physical
and temporal demand, performance (0 = perfect, 100 = failure), effort, frustration.
The **raw TLX** is their mean (Hart 2006). The optional weights come from the 15
pairwise comparisons of the subscales ("which contributed more to your workload?"): a
subscale's weight is how often it was chosen (0–5, 15 in all), and the **weighted TLX**
is ``Σ wᵢ sᵢ / 15``.

:func:`simulated_response` stands in for a person's ratings in simulated studies: a
model of how the block went (the force felt, collisions, goals missed) plus the
participant's own offset and noise. It exists so that the analysis and the power table
have a questionnaire to work on; it is not a model of human workload.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from safeteleop.study.human.tables import SUBSCALES

#: The 15 pairs of the weighting step, in a fixed order.
PAIRS = tuple(itertools.combinations(SUBSCALES, 2))


def check_scores(scores: Mapping[str, Any]) -> dict[str, int]:
    """Return the six ratings as whole numbers, each checked to be 0–100 in steps of 5.

    Parameters
    ----------
    scores : mapping
        ``{subscale: rating}`` (numbers or their text, as a form sends them).

    Returns
    -------
    dict
        ``{subscale: int}`` in :data:`~safeteleop.study.human.tables.SUBSCALES` order.

    Raises
    ------
    ValueError
        Naming the subscale that is missing or out of range.
    """
    checked = {}
    for name in SUBSCALES:
        if name not in scores:
            raise ValueError(f"NASA-TLX: the {name} rating is missing")
        text = str(scores[name]).strip()
        if not text.isdigit() or int(text) > 100 or int(text) % 5:
            raise ValueError(
                f"NASA-TLX: {name} must be a whole number 0-100 in steps of 5, got {text!r}"
            )
        checked[name] = int(text)
    return checked


def weights(choices: Sequence[str]) -> dict[str, int]:
    """Return each subscale's weight from the 15 choices of the pairwise comparisons.

    Parameters
    ----------
    choices : sequence of str
        The subscale chosen in each pair of :data:`PAIRS`, in that order.

    Returns
    -------
    dict
        ``{subscale: times chosen}``, summing to 15.

    Raises
    ------
    ValueError
        If there are not 15 choices or one is not of its pair.
    """
    if len(choices) != len(PAIRS):
        raise ValueError(f"NASA-TLX weights: expected {len(PAIRS)} choices, got {len(choices)}")
    tally = dict.fromkeys(SUBSCALES, 0)
    for pair, choice in zip(PAIRS, choices, strict=True):
        if choice not in pair:
            raise ValueError(
                f"NASA-TLX weights: the choice of {pair} must be one of them, got {choice!r}"
            )
        tally[choice] += 1
    return tally


def scored(scores: Mapping[str, Any], choices: Sequence[str] | None = None) -> dict[str, Any]:
    """Return a response row's ratings, raw TLX and (with ``choices``) weighted TLX.

    Parameters
    ----------
    scores : mapping
        The six ratings.
    choices : sequence of str, optional
        The 15 pairwise choices.

    Returns
    -------
    dict
        The six ratings, ``raw_tlx`` and ``weighted_tlx`` (NaN without weights).
    """
    ratings = check_scores(scores)
    raw = sum(ratings.values()) / len(SUBSCALES)
    weighted = float("nan")
    if choices is not None:
        tally = weights(choices)
        weighted = sum(tally[name] * ratings[name] for name in SUBSCALES) / len(PAIRS)
    return {**ratings, "raw_tlx": float(raw), "weighted_tlx": float(weighted)}


def simulated_response(
    block: Sequence[Mapping[str, Any]], peak_force_n: float, seed: Sequence[int]
) -> dict[str, int]:
    """Return simulated ratings of a block from its trials' metrics.

    Parameters
    ----------
    block : sequence of mapping
        The block's measured trials' metrics (``force_rms_n``, ``collided``,
        ``completed``).
    peak_force_n : float
        The device's peak force, N (what "a strong force" is measured against).
    seed : sequence of int
        Seeds the participant's offset and the noise.

    Returns
    -------
    dict
        ``{subscale: rating}``, 0–100 in steps of 5.
    """
    force = float(np.mean([t["force_rms_n"] for t in block])) / peak_force_n
    collided = float(np.mean([bool(t["collided"]) for t in block]))
    missed = float(np.mean([not t["completed"] for t in block]))
    person = np.random.default_rng(list(seed[:1])).normal(0.0, 8.0)  # the same for every block
    noise = np.random.default_rng(list(seed)).normal(0.0, 6.0, len(SUBSCALES))
    base = {
        "mental": 35 + 20 * missed + 10 * collided,
        "physical": 15 + 120 * force,
        "temporal": 30 + 15 * missed,
        "performance": 15 + 45 * missed + 35 * collided,
        "effort": 30 + 60 * force + 20 * missed,
        "frustration": 15 + 35 * collided + 30 * missed + 40 * force,
    }
    return {
        name: int(5 * round(float(np.clip(base[name] + person + noise[i], 0, 100)) / 5))
        for i, name in enumerate(SUBSCALES)
    }
