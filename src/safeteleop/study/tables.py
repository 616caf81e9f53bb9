"""The sweep's numbers in tables: per-group summaries and Markdown.

:func:`summarise` reduces the per-run columns of ``results.csv`` to one row per group
(bounded fraction, small-gain numbers, the characteristics C1–C4 of
:data:`CHARACTERISTICS`, the L2 inequality); :func:`markdown_table` writes rows as a
Markdown table for ``report.md``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from safeteleop.law.projection.l2_gain import l2_holds

#: The per-run characteristics' columns and their titles in the report.
CHARACTERISTICS = {
    "c1": "C1",
    "c2": "C2",
    "c2_closeness": "C2 closeness",
    "c2_speed": "C2 speed",
    "c3": "C3",
    "c4": "C4",
}


def summarise(
    columns: dict[str, np.ndarray], by: Sequence[str], where: np.ndarray | None = None
) -> list[dict[str, Any]]:
    """Return one summary row per group of ``by`` (fractions and medians).

    Parameters
    ----------
    columns : dict of str to numpy.ndarray
        The results.
    by : sequence of str
        Grouping columns.
    where : numpy.ndarray, optional
        Row mask.

    Returns
    -------
    list of dict
        Rows with ``runs``, ``bounded``, ``collided``, ``violated`` (L2 margin < 0),
        ``median_max_force``, ``median_rms_error``.
    """
    mask = np.ones(len(columns["bounded"]), dtype=bool) if where is None else where
    keys = sorted(
        {tuple(columns[b][i] for b in by) for i in np.flatnonzero(mask)},
        key=lambda key: tuple(str(x) for x in key),
    )
    rows = []
    for key in keys:
        group = mask.copy()
        for name, value in zip(by, key, strict=True):
            group &= columns[name] == value
        rows.append(
            {
                **dict(zip(by, key, strict=True)),
                "runs": int(group.sum()),
                "bounded": float(columns["bounded"][group].mean()),
                "collided": float(columns["collided"][group].mean()),
                "violated": float(
                    (~l2_holds(columns["margin"][group], columns["bound"][group])).mean()
                ),
                "median_max_force": float(np.median(columns["max_force"][group])),
                "median_rms_error": float(np.median(columns["rms_force_error"][group])),
            }
        )
    return rows


def markdown_table(rows: Iterable[dict[str, Any]], names: Sequence[str]) -> str:
    """Return ``rows`` as a Markdown table of the columns ``names`` (shares in per cent)."""
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    for row in rows:
        cells = []
        for name in names:
            value = row[name]
            cells.append(
                f"{value:.1%}"
                if name
                in (
                    "bounded",
                    "collided",
                    "violated",
                    "paused",
                    "diverged",
                    "all four",
                    *CHARACTERISTICS.values(),
                )
                else f"{value:.3g}"
                if isinstance(value, float)
                else str(value)
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def where(
    columns: dict[str, np.ndarray], base: np.ndarray | None = None, **equal: Any
) -> np.ndarray:
    """Return the runs of ``base`` (default: every run) whose ``columns`` equal ``equal``.

    Parameters
    ----------
    columns : dict of str to numpy.ndarray
        The per-run columns.
    base : numpy.ndarray, optional
        A mask of the runs to choose among.
    **equal : Any
        Column name and value, e.g. ``condition="L2 k=1 E_max=0"``.

    Returns
    -------
    numpy.ndarray
        The boolean mask.
    """
    some = next(iter(columns.values()))
    mask = np.ones(len(some), dtype=bool) if base is None else base.copy()
    for name, value in equal.items():
        mask &= columns[name] == value
    return mask
