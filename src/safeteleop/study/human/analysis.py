"""The study's statistics: within-participant comparisons of the conditions.

Every participant flies every condition, so each metric is compared within
participants, without assuming normality (the custom of haptics and HRI studies):

1. per participant and condition, the mean of their measured trials (practice trials
   left out); ``completion_s`` over completed trials only;
2. per metric, the **Friedman** test across conditions (:func:`scipy.stats.friedmanchisquare`)
   and its effect size **Kendall's W** = χ² / (N (k − 1));
3. every pair of conditions, the **Wilcoxon signed-rank** test
   (:func:`scipy.stats.wilcoxon` with SciPy's defaults), its p-values adjusted over the
   pairs of that metric by **Holm**'s step-down method, and the **matched-pairs
   rank-biserial** correlation r = (R⁺ − R⁻)/(R⁺ + R⁻) over the non-zero differences
   (Kerby 2014), positive when the first condition is larger.

A participant with no value in some condition for a metric (a trial missing, or no
completed trial for ``completion_s``) is left out of that metric's tests and listed in
its ``excluded``. The raw NASA-TLX of ``responses.csv`` is analysed the same way.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

#: The metrics of ``trials.csv`` that are compared, and how each participant's trials
#: are summarised (``collided``, ``completed``: the share of trials with a collision, or
#: that reached the goal).
METRICS = ("collided", "completed", "min_clearance_m", "completion_s", "force_rms_n")
TLX = "raw_tlx"


def participant_means(
    rows: Sequence[dict[str, str]], metric: str, conditions: Sequence[str]
) -> dict[str, dict[str, float]]:
    """Return ``{participant: {condition: mean}}`` of ``metric`` over measured trials.

    Parameters
    ----------
    rows : sequence of dict
        Rows of ``trials.csv`` (or of ``responses.csv`` for :data:`TLX`).
    metric : str
        The column.
    conditions : sequence of str
        The study's conditions (rows of others are ignored).

    Returns
    -------
    dict
        Means; a condition without a value is absent.
    """
    values: dict[str, dict[str, list[float]]] = {}
    for row in rows:
        if row.get("practice") == "true" or row["condition"] not in conditions:
            continue
        text = row[metric]
        if text == "":
            continue  # a trial never completed has no completion time
        value = 1.0 if text == "true" else 0.0 if text == "false" else float(text)
        values.setdefault(row["participant"], {}).setdefault(row["condition"], []).append(value)
    return {
        participant: {condition: float(np.mean(v)) for condition, v in by_condition.items()}
        for participant, by_condition in values.items()
    }


def holm(p_values: Sequence[float | None]) -> list[float | None]:
    """Return Holm's step-down adjustment of ``p_values`` (None stays None).

    Parameters
    ----------
    p_values : sequence of float or None
        One family of p-values.

    Returns
    -------
    list
        Adjusted p-values, each ``max_{j ≤ i} min(1, (m − j) p_(j))`` in sorted order.
    """
    known = [(p, i) for i, p in enumerate(p_values) if p is not None]
    m = len(known)
    adjusted: list[float | None] = [None] * len(p_values)
    running = 0.0
    for rank, (p, i) in enumerate(sorted(known)):
        running = max(running, min(1.0, (m - rank) * p))
        adjusted[i] = running
    return adjusted


def rank_biserial(a: ArrayLike, b: ArrayLike) -> float | None:
    """Return the matched-pairs rank-biserial correlation of ``a − b`` (None: no difference).

    Parameters
    ----------
    a, b : array_like
        Paired values.

    Returns
    -------
    float or None
        ``(R⁺ − R⁻) / (R⁺ + R⁻)`` over the non-zero differences, in [−1, 1].
    """
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d = d[d != 0]
    if d.size == 0:
        return None
    ranks = stats.rankdata(np.abs(d))
    return float((ranks[d > 0].sum() - ranks[d < 0].sum()) / ranks.sum())


def friedman(table: np.ndarray) -> dict[str, float | None]:
    """Return the Friedman test of a ``(participants, conditions)`` table (rows with NaN left out).

    Parameters
    ----------
    table : numpy.ndarray
        One row per participant, one column per condition.

    Returns
    -------
    dict
        ``statistic`` and ``p`` (None with fewer than 3 conditions or 2 complete rows,
        or no variation within the rows).
    """
    complete = table[~np.any(np.isnan(table), axis=1)]
    if complete.shape[1] < 3 or complete.shape[0] < 2:
        return {"statistic": None, "p": None}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no variation: NaN, said as None
        result = stats.friedmanchisquare(*complete.T)
    return {"statistic": _number(result.statistic), "p": _number(result.pvalue)}


def friedman_p(table: np.ndarray) -> float | None:
    """Return the Friedman test's p-value of a table (:func:`friedman`)."""
    return friedman(table)["p"]


def _number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def compare(means: dict[str, dict[str, float]], conditions: Sequence[str]) -> dict[str, Any]:
    """Compare the conditions on one metric's participant means (see the module docstring).

    Parameters
    ----------
    means : dict
        ``{participant: {condition: mean}}`` (:func:`participant_means`).
    conditions : sequence of str
        The conditions, in the study's order.

    Returns
    -------
    dict
        ``n``, ``included``, ``excluded``, per-condition ``median``/``q1``/``q3``,
        ``friedman`` (``statistic``, ``p``; None with fewer than 3 conditions or no
        variation), ``kendall_w``, and ``pairs`` (``a``, ``b``, ``statistic``, ``p``,
        ``p_holm``, ``r``).
    """
    included = sorted(p for p, row in means.items() if all(c in row for c in conditions))
    excluded = sorted(set(means) - set(included))
    table = np.array([[means[p][c] for c in conditions] for p in included]).reshape(
        len(included), len(conditions)
    )
    summary = {
        c: {
            "median": _number(float(np.median(table[:, j]))) if included else None,
            "q1": _number(float(np.percentile(table[:, j], 25))) if included else None,
            "q3": _number(float(np.percentile(table[:, j], 75))) if included else None,
        }
        for j, c in enumerate(conditions)
    }
    omnibus = friedman(table)
    kendall_w = None
    if omnibus["statistic"] is not None:
        kendall_w = omnibus["statistic"] / (len(included) * (len(conditions) - 1))
    pairs: list[dict[str, Any]] = []
    for (i, a), (j, b) in itertools.combinations(enumerate(conditions), 2):
        statistic = p = None
        if len(included) >= 1:
            with warnings.catch_warnings():
                warnings.simplefilter(
                    "ignore"
                )  # SciPy's notes on small samples and zero differences
                result = stats.wilcoxon(table[:, i], table[:, j])
            statistic, p = _number(result.statistic), _number(result.pvalue)
        pairs.append(
            {
                "a": a,
                "b": b,
                "statistic": statistic,
                "p": p,
                "r": rank_biserial(table[:, i], table[:, j]),
            }
        )
    for pair, adjusted in zip(pairs, holm([pair["p"] for pair in pairs]), strict=True):
        pair["p_holm"] = adjusted
    return {
        "n": len(included),
        "included": included,
        "excluded": excluded,
        "conditions": summary,
        "friedman": omnibus,
        "kendall_w": kendall_w,
        "pairs": pairs,
    }


def analyze(
    trials: Sequence[dict[str, str]],
    responses: Sequence[dict[str, str]],
    conditions: Sequence[str],
    participants: Sequence[str],
) -> dict[str, Any]:
    """Return the study's statistics: every metric and the raw TLX (:func:`compare`).

    Parameters
    ----------
    trials, responses : sequence of dict
        Rows of ``trials.csv`` and ``responses.csv``.
    conditions : sequence of str
        The study's conditions.
    participants : sequence of str
        The schedule's participants (one who flew nothing is listed as excluded).

    Returns
    -------
    dict
        ``{"metrics": {name: compare(...)}, "conditions": [...], "participants": [...]}``.
    """
    metrics = {}
    for metric, rows in [*((m, trials) for m in METRICS), (TLX, responses)]:
        means = participant_means(rows, metric, conditions)
        result = compare(means, conditions)
        result["excluded"] = sorted(set(participants) - set(result["included"]))
        metrics[metric] = result
    return {"conditions": list(conditions), "participants": list(participants), "metrics": metrics}
