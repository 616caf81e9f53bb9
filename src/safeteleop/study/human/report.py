"""The study's report: a table per metric, and ``report.html`` with its figures.

Each metric gets a box-and-strip figure: a box per condition (median, quartiles, whiskers
at 1.5 IQR) over the participants' means, each participant a dot, and one line per
participant joining their conditions, so that a within-participant effect shows as lines
that slope the same way. ``report.html`` holds the figures (PNG, inline), the
statistics of :mod:`~safeteleop.study.human.analysis`, the design (schedule and its
balance) and the exclusions. It is one self-contained file: no script, nothing fetched.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; no display is needed or assumed

import matplotlib.pyplot as plt
import numpy as np

from safeteleop.study.human.design import Slot, balance

#: How each metric is named in the report.
TITLES = {
    "collided": "collisions (share of trials)",
    "completed": "goal reached (share of trials)",
    "min_clearance_m": "smallest clearance (m)",
    "completion_s": "completion time (s)",
    "force_rms_n": "RMS device force (N)",
    "raw_tlx": "raw NASA-TLX (0-100)",
}


def _p(value: float | None) -> str:
    if value is None:
        return "–"
    return "<0.001" if value < 0.001 else f"{value:.3f}"


def _g(value: float | None) -> str:
    return "–" if value is None else f"{value:.3g}"


def table(result: dict[str, Any]) -> str:
    """Return the statistics as plain text: per metric its summary, Friedman and pairs.

    Parameters
    ----------
    result : dict
        :func:`~safeteleop.study.human.analysis.analyze`'s result.

    Returns
    -------
    str
        The table.
    """
    conditions = result["conditions"]
    width = max(len(c) for c in conditions)
    lines = []
    for metric, stats in result["metrics"].items():
        friedman = stats["friedman"]
        lines.append(
            f"{TITLES.get(metric, metric)}: N = {stats['n']}, Friedman χ² = "
            f"{_g(friedman['statistic'])}, p = {_p(friedman['p'])}, "
            f"Kendall's W = {_g(stats['kendall_w'])}"
            + (f"; excluded {', '.join(stats['excluded'])}" if stats["excluded"] else "")
        )
        for condition in conditions:
            s = stats["conditions"][condition]
            lines.append(
                f"  {condition:<{width}}  median {_g(s['median']):>8}  "
                f"IQR [{_g(s['q1'])}, {_g(s['q3'])}]"
            )
        for pair in stats["pairs"]:
            lines.append(
                f"  {pair['a']} vs {pair['b']}: Wilcoxon p = {_p(pair['p'])}, "
                f"Holm p = {_p(pair['p_holm'])}, r = {_g(pair['r'])}"
            )
        lines.append("")
    return "\n".join(lines)


def figure(metric: str, means: dict[str, dict[str, float]], conditions: Sequence[str]) -> bytes:
    """Return the box-and-strip PNG of one metric (see the module docstring).

    Parameters
    ----------
    metric : str
        The metric.
    means : dict
        ``{participant: {condition: mean}}``.
    conditions : sequence of str
        The x axis, in order.

    Returns
    -------
    bytes
        The PNG.
    """
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(conditions), 3.6))
    x = np.arange(len(conditions))
    for _, row in sorted(means.items()):
        points = [(i, row[c]) for i, c in enumerate(conditions) if c in row]
        if points:
            xs, ys = zip(*points, strict=True)
            ax.plot(xs, ys, color="0.6", linewidth=0.8, alpha=0.7, zorder=1)
            ax.scatter(xs, ys, s=14, color="tab:blue", zorder=3)
    columns = [[row[c] for row in means.values() if c in row] for c in conditions]
    ax.boxplot(
        [col if col else [np.nan] for col in columns],
        positions=x,
        widths=0.5,
        showfliers=False,
        zorder=2,
    )
    ax.set_xticks(x, conditions, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(TITLES.get(metric, metric), fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


def report_html(
    result: dict[str, Any],
    means: dict[str, dict[str, dict[str, float]]],
    slots: Sequence[Slot],
    title: str,
) -> str:
    """Return ``report.html``: figures, statistics, the design and the exclusions.

    Parameters
    ----------
    result : dict
        :func:`~safeteleop.study.human.analysis.analyze`'s result.
    means : dict
        ``{metric: {participant: {condition: mean}}}``.
    slots : sequence of Slot
        The schedule.
    title : str
        The page's title.

    Returns
    -------
    str
        The HTML.
    """
    e = html.escape
    conditions = result["conditions"]
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{e(title)}</title><style>body{{font-family:sans-serif;max-width:70em;"
        "margin:2em auto}table{border-collapse:collapse}td,th{border:1px solid #ccc;"
        "padding:2px 6px;font-size:90%}</style></head><body>",
        f"<h1>{e(title)}</h1>",
        f"<p>{len(result['participants'])} participants, {len(conditions)} conditions. "
        "Per participant the mean of their measured trials; Friedman across conditions, "
        "pairwise Wilcoxon signed-rank with Holm's correction, Kendall's W and the "
        "matched-pairs rank-biserial r.</p>",
    ]
    for metric, stats in result["metrics"].items():
        png = base64.b64encode(figure(metric, means[metric], conditions)).decode()
        friedman = stats["friedman"]
        parts += [
            f"<h2>{e(TITLES.get(metric, metric))}</h2>",
            f"<img alt='{e(metric)} by condition' src='data:image/png;base64,{png}'>",
            f"<p>N = {stats['n']}; Friedman χ² = {_g(friedman['statistic'])}, "
            f"p = {_p(friedman['p'])}; Kendall's W = {_g(stats['kendall_w'])}.</p>",
            "<table><tr><th>condition</th><th>median</th><th>IQR</th></tr>",
            *(
                f"<tr><td>{e(c)}</td><td>{_g(s['median'])}</td>"
                f"<td>{_g(s['q1'])} – {_g(s['q3'])}</td></tr>"
                for c in conditions
                for s in (stats["conditions"][c],)
            ),
            "</table><table><tr><th>a</th><th>b</th><th>Wilcoxon p</th><th>Holm p</th>"
            "<th>r</th></tr>",
            *(
                f"<tr><td>{e(p['a'])}</td><td>{e(p['b'])}</td><td>{_p(p['p'])}</td>"
                f"<td>{_p(p['p_holm'])}</td><td>{_g(p['r'])}</td></tr>"
                for p in stats["pairs"]
            ),
            "</table>",
        ]
    design = balance(slots)
    parts += [
        "<h2>Design</h2>",
        "<p>A Williams design: "
        + (
            "balanced for positions and first-order carry-over."
            if design.balanced
            else "<b>not fully balanced</b> (the number of participants "
            "is not a multiple of the design's block)."
        )
        + "</p>",
        "<table><tr><th>participant</th>"
        + "".join(f"<th>{i}</th>" for i in range(1, len(conditions) + 1))
        + "</tr>",
    ]
    for participant in dict.fromkeys(s.participant for s in slots):
        order = sorted((s for s in slots if s.participant == participant), key=lambda s: s.position)
        parts.append(
            f"<tr><td>{e(participant)}</td>"
            + "".join(f"<td>{e(s.condition)}</td>" for s in order)
            + "</tr>"
        )
    parts.append("</table><h2>Exclusions</h2><ul>")
    excluded = [(m, s["excluded"]) for m, s in result["metrics"].items() if s["excluded"]]
    for metric, who in excluded:
        parts.append(
            f"<li>{e(TITLES.get(metric, metric))}: {e(', '.join(who))} "
            "(no value in some condition)</li>"
        )
    if not excluded:
        parts.append("<li>none</li>")
    parts.append("</ul></body></html>\n")
    return "\n".join(parts)
