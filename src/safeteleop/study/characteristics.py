r"""The paper's checks on a log: the L2 inequality and the characteristics C1–C4 (Goal 2).

Each characteristic is checked as the paper states it, so that each can fail (the tests
give every check a law or a log that fails it):

- **C1** — "If the quadrotor is far away from obstacles, or if the quadrotor is
  stationary, then F = 0." Two parts, each judged on its own: ``F = 0`` at every sample
  where the CBF asks for nothing (``F_ref = 0``: far from obstacles), and ``F = 0`` at
  every sample where the UAV is stationary with a zero command (a law with memory can
  still push there).
- **C2** — "The force is approximately proportional to the distance and the velocity of
  the quadrotor in the direction of the obstacle (the faster and the closer, the higher
  the force). If the robot is moving away from an obstacle, no force should be
  generated." Over the warned samples (``F_ref ≠ 0``) in front of the obstacles
  (``h ≥ 0``: behind one the airframe has already hit it), ``|F|`` grows with closeness
  ``−h`` *and* with approach speed ``−ḣ = −∇hᵀv`` of the nearest obstacle (Spearman
  ρ > 0 at the 5 % level, each); at every warned sample ``F`` points along ``F_ref``; and
  ``F = 0`` while moving away from every obstacle.
- **C3** — "The total amount of force received by the user should be bounded and
  approximately proportional for bounded inputs": the L2 inequality
  ``∫‖F‖²dt ≤ (1/k²)∫‖x2d‖²dt + (2/k)(V(0) + E(0))`` holds, up to a rounding tolerance
  relative to the bound (:func:`~safeteleop.law.projection.l2_gain.l2_holds`).
- **C4** — "the bounds on the output force should be applied over the entire trajectory,
  not at every time instant independently (... some form of memory)": the law guarantees
  the trajectory bound, C3 holds on the log, and the *rendered* force exceeds the static
  per-instant bound ``‖x2d‖/k`` at some sample (a force drawn from the trajectory's
  budget: the energy the UAV sheds or the tank; force while ``x2d = 0`` is one case). A
  static saturation at ``‖x2d‖/k`` keeps C3 and fails C4.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from safeteleop.law.cbf.barriers import Barrier
from safeteleop.law.projection.l2_gain import l2_bound, l2_holds
from safeteleop.law.projection.storage import storage
from safeteleop.law.registry import Law
from safeteleop.loop.simulation import SimulationResult

#: Force (m/s²) below which a force counts as zero.
ZERO_FORCE = 1e-9
#: Speed (m/s) below which the UAV and the command count as stationary.
STATIONARY_SPEED = 1e-3


@dataclass(frozen=True)
class Check:
    """The outcome of one characteristic, with the reason in words."""

    passed: bool
    reason: str

    def as_dict(self) -> dict[str, object]:
        """Return ``{"pass": bool, "reason": str}``."""
        return {"pass": self.passed, "reason": self.reason}


def l2_inequality(run: SimulationResult, k: float, k_v: float, E0: float = 0.0) -> dict[str, float]:
    """Return the force energy, the L2 bound and its margin on a run.

    Parameters
    ----------
    run : SimulationResult
        The log.
    k : float
        The gain parameter of the bound.
    k_v : float
        Storage scale (for ``V(0)``).
    E0 : float
        Initial tank energy.

    Returns
    -------
    dict
        ``force_energy`` ∫‖F‖²dt, ``input_energy`` ∫‖x2d‖²dt, ``bound`` and
        ``margin`` (bound − force energy; negative means violated).
    """
    force_energy = float(np.sum(run.F**2) * run.dt)
    input_energy = float(np.sum(run.x2d**2) * run.dt)
    bound = float(l2_bound(input_energy, k, storage(run.v[0], k_v), E0))
    return {
        "force_energy": force_energy,
        "input_energy": input_energy,
        "bound": bound,
        "margin": bound - force_energy,
    }


def _norms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(x * x, axis=-1))


def spearman_columns(
    x: np.ndarray, y: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spearman's ρ of ``x`` against ``y`` in every column, over the samples of ``mask``.

    The statistic and two-sided p-value of :func:`scipy.stats.spearmanr` (average ranks
    for ties, the t-distribution with ``n − 2`` degrees of freedom), for many runs at once.

    Parameters
    ----------
    x, y : numpy.ndarray
        Samples, ``(T, N)``: column ``j`` is run ``j``.
    mask : numpy.ndarray of bool
        ``(T, N)``: the samples of each run that count.

    Returns
    -------
    rho, p_value : numpy.ndarray
        ``(N,)``; NaN where a run has fewer than 3 samples or either variable is constant.
    count : numpy.ndarray of int
        ``(N,)``: the samples of each run.
    """
    count = mask.sum(axis=0)
    ranked = [
        stats.rankdata(np.where(mask, value, np.nan), axis=0, nan_policy="omit") for value in (x, y)
    ]
    centred = [np.where(mask, r - np.nansum(r, axis=0) / np.maximum(count, 1), 0.0) for r in ranked]
    spread = np.sqrt(np.sum(centred[0] ** 2, axis=0) * np.sum(centred[1] ** 2, axis=0))
    defined = (count >= 3) & (spread > 0.0)
    rho = np.full(count.shape, np.nan)
    rho[defined] = np.clip(
        np.sum(centred[0] * centred[1], axis=0)[defined] / spread[defined], -1.0, 1.0
    )
    dof = count - 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = rho * np.sqrt(dof / ((rho + 1.0) * (1.0 - rho)))
    p_value = np.where(defined, 2.0 * stats.t.sf(np.abs(t), np.maximum(dof, 1.0)), np.nan)
    return rho, p_value, count


@dataclass(frozen=True)
class RunCharacteristics:
    """C1–C4's statistics of ``N`` runs (arrays ``(N,)``), from :class:`CharacteristicsTally`.

    Attributes
    ----------
    quiet, worst_quiet : numpy.ndarray
        Samples with ``F_ref = 0`` and the largest ``|F|`` among them, m/s².
    still, worst_still : numpy.ndarray
        Samples stationary with a zero command and the largest ``|F|`` among them.
    away, worst_away : numpy.ndarray
        Samples moving away from every obstacle and the largest ``|F|`` among them.
    warned, graded : numpy.ndarray
        Samples with ``F_ref ≠ 0``, and those of them in front of every obstacle (``h ≥ 0``).
    rho_closeness, p_closeness, rho_speed, p_speed : numpy.ndarray
        Spearman's ρ of ``|F|`` against ``−h`` and against ``−ḣ`` of the nearest obstacle,
        over the graded samples, and its p-value (NaN where undefined).
    aligned : numpy.ndarray of bool
        ``F · F_ref ≥ 0`` at every warned sample.
    above, above_without_input : numpy.ndarray
        Samples where ``|F|`` exceeds ``‖x2d‖/k``, and those of them with ``x2d = 0``.
    above_ratio : numpy.ndarray
        The largest ``|F| k/‖x2d‖`` where ``x2d ≠ 0`` (0 where never above).
    """

    quiet: np.ndarray
    worst_quiet: np.ndarray
    still: np.ndarray
    worst_still: np.ndarray
    away: np.ndarray
    worst_away: np.ndarray
    warned: np.ndarray
    graded: np.ndarray
    rho_closeness: np.ndarray
    p_closeness: np.ndarray
    rho_speed: np.ndarray
    p_speed: np.ndarray
    aligned: np.ndarray
    above: np.ndarray
    above_without_input: np.ndarray
    above_ratio: np.ndarray

    def c1(self) -> np.ndarray:
        """C1 of every run: no force where ``F_ref = 0``, none while stationary."""
        return (self.worst_quiet <= ZERO_FORCE) & (self.worst_still <= ZERO_FORCE)

    def grows(self) -> tuple[np.ndarray, np.ndarray]:
        """Whether ``|F|`` grows with closeness and with approach speed (ρ > 0, p < 0.05).

        Vacuously true for a run with fewer than 3 graded samples.
        """
        vacuous = self.graded < 3
        return tuple(
            vacuous | ((rho > 0.0) & (p < 0.05))  # type: ignore[return-value]
            for rho, p in ((self.rho_closeness, self.p_closeness), (self.rho_speed, self.p_speed))
        )

    def c2(self) -> np.ndarray:
        """C2 of every run: growth with closeness and speed, along ``F_ref``, none away."""
        closeness, speed = self.grows()
        return (self.worst_away <= ZERO_FORCE) & closeness & speed & self.aligned

    def c4(self, guaranteed: bool, c3: np.ndarray) -> np.ndarray:
        """C4 of every run: a guaranteed law, C3 holding, the force above ``‖x2d‖/k``."""
        return np.asarray(c3, dtype=bool) & (self.above > 0) & guaranteed


class CharacteristicsTally:
    """C1–C4's statistics of ``N`` runs, added as the runs are flown (vectorised over runs).

    Everything but C2's rank correlations is a running count or maximum; for those the
    tally keeps ``|F|``, closeness and approach speed at the warned samples (three numbers
    per sample and run).

    Parameters
    ----------
    barriers : sequence of Barrier
        The obstacles.
    N : int
        Runs.
    k : float
        The law's gain parameter (the static bound ``‖x2d‖/k`` of C4).
    """

    def __init__(self, barriers: Sequence[Barrier], N: int, k: float) -> None:
        self.barriers = tuple(barriers)
        self.k = float(k)
        counts = ("quiet", "still", "away", "warned", "graded", "above", "above_without_input")
        self._count = {name: np.zeros(N, dtype=np.int64) for name in counts}
        self._worst = {name: np.zeros(N) for name in ("quiet", "still", "away", "ratio")}
        self._misaligned = np.zeros(N, dtype=bool)
        self._series: list[tuple[np.ndarray, ...]] = []

    def add(
        self,
        p: np.ndarray,
        v: np.ndarray,
        x2d: np.ndarray,
        F: np.ndarray,
        F_ref: np.ndarray,
        h: np.ndarray | None = None,
    ) -> None:
        """Add samples: arrays ``(N, m)`` (one step) or ``(T, N, m)`` (``T`` steps).

        ``h``, ``(…, N, nb)``, is computed from ``p`` when not given.
        """
        p, v, x2d, F, F_ref = (
            np.asarray(a, dtype=float).reshape((-1,) + np.shape(a)[-2:])
            for a in (p, v, x2d, F, F_ref)
        )
        if h is None:
            h = np.stack([b.value(p) for b in self.barriers], axis=-1)
        h = np.asarray(h, dtype=float).reshape(p.shape[:2] + (-1,))
        gradients = [b.gradient(p) for b in self.barriers]
        rate = np.stack([np.sum(g * v, axis=-1) for g in gradients], axis=-1)
        commanded = np.stack([np.sum(g * x2d, axis=-1) for g in gradients], axis=-1)
        force, reference = _norms(F), _norms(F_ref)
        command = _norms(x2d)
        masks = {
            "quiet": reference <= ZERO_FORCE,
            "still": (_norms(v) <= STATIONARY_SPEED) & (command <= STATIONARY_SPEED),
            "away": np.all((rate >= 0.0) & (commanded >= rate) & (h >= 0.0), axis=-1),
        }
        for name, mask in masks.items():
            self._count[name] += mask.sum(axis=0)
            np.maximum(
                self._worst[name], np.max(np.where(mask, force, 0.0), axis=0), out=self._worst[name]
            )
        warned = ~masks["quiet"]
        self._count["warned"] += warned.sum(axis=0)
        self._misaligned |= np.any(warned & (np.sum(F * F_ref, axis=-1) < -ZERO_FORCE), axis=0)
        static = command / self.k
        above = force > static * (1 + 1e-6) + ZERO_FORCE
        without_input = above & (static <= ZERO_FORCE)
        with_input = above & ~without_input
        self._count["above"] += above.sum(axis=0)
        self._count["above_without_input"] += without_input.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(with_input, force / static, 0.0)
        np.maximum(self._worst["ratio"], np.max(ratio, axis=0), out=self._worst["ratio"])
        nearest = np.argmin(h, axis=-1)[..., None]
        closeness = -np.take_along_axis(h, nearest, axis=-1)[..., 0]
        speed = -np.take_along_axis(rate, nearest, axis=-1)[..., 0]
        # Closeness grades a warning only in front of the obstacles (behind one, the airframe
        # has hit it: a held push through the wall is not "closer").
        graded = warned & (closeness <= 0.0)
        self._count["graded"] += graded.sum(axis=0)
        self._series.append((graded, force, closeness, speed))

    def result(self) -> RunCharacteristics:
        """Return every run's statistics so far."""
        warned, force, closeness, speed = (
            np.concatenate(parts, axis=0) for parts in zip(*self._series, strict=True)
        )
        rho_close, p_close, _ = spearman_columns(force, closeness, warned)
        rho_speed, p_speed, _ = spearman_columns(force, speed, warned)
        c, w = self._count, self._worst
        return RunCharacteristics(
            quiet=c["quiet"],
            worst_quiet=w["quiet"],
            still=c["still"],
            worst_still=w["still"],
            away=c["away"],
            worst_away=w["away"],
            warned=c["warned"],
            graded=c["graded"],
            rho_closeness=rho_close,
            p_closeness=p_close,
            rho_speed=rho_speed,
            p_speed=p_speed,
            aligned=~self._misaligned,
            above=c["above"],
            above_without_input=c["above_without_input"],
            above_ratio=w["ratio"],
        )


def run_characteristics(
    run: SimulationResult, barriers: Sequence[Barrier], k: float
) -> RunCharacteristics:
    """Return C1–C4's statistics of one log (arrays of one run)."""
    tally = CharacteristicsTally(barriers, 1, k)
    tally.add(
        run.p[:, None],
        run.v[:, None],
        run.x2d[:, None],
        run.F[:, None],
        run.F_ref[:, None],
        run.h[:, None],
    )
    return tally.result()


def _verdict(passed: bool) -> str:
    return "ok" if passed else "FAILS"


def _one(value: np.ndarray) -> float:
    return float(np.asarray(value).reshape(-1)[0])


def check_c1(run: RunCharacteristics) -> Check:
    """C1: no force where the CBF asks for none, and none while stationary.

    Parameters
    ----------
    run : RunCharacteristics
        The statistics of one log (:func:`run_characteristics`).

    Returns
    -------
    Check
        The outcome; its reason gives both parts.
    """
    far_ok = _one(run.worst_quiet) <= ZERO_FORCE
    still_ok = _one(run.worst_still) <= ZERO_FORCE
    reason = (
        f"far (F_ref = 0, {int(_one(run.quiet))} samples): max |F| = "
        f"{_one(run.worst_quiet):.3g} m/s² {_verdict(far_ok)}; stationary with zero "
        f"command ({int(_one(run.still))} samples): max |F| = "
        f"{_one(run.worst_still):.3g} {_verdict(still_ok)}"
    )
    return Check(bool(run.c1()[0]), reason)


def check_c2(run: RunCharacteristics) -> Check:
    """C2: the force grows with closeness and approach speed; none while moving away.

    Parameters
    ----------
    run : RunCharacteristics
        The statistics of one log (:func:`run_characteristics`).

    Returns
    -------
    Check
        The outcome; its reason gives every part.
    """
    warned, graded = int(_one(run.warned)), int(_one(run.graded))
    close_ok, speed_ok = (bool(g[0]) for g in run.grows())
    if graded < 3:
        close_text = speed_text = f"vacuous ({graded} graded samples)"
    else:
        close_text, speed_text = (
            "rho undefined (a constant)"
            if np.isnan(_one(rho))
            else f"rho = {_one(rho):.2f} (p = {_one(p):.2g})"
            for rho, p in ((run.rho_closeness, run.p_closeness), (run.rho_speed, run.p_speed))
        )
    aligned = bool(run.aligned[0])
    away_ok = _one(run.worst_away) <= ZERO_FORCE
    reason = (
        f"over {graded} of {warned} warned samples (those in front of the obstacles) "
        f"|F| against closeness -h: "
        f"{close_text} {_verdict(close_ok)}, against approach speed -dh/dt: "
        f"{speed_text} {_verdict(speed_ok)}; F along F_ref: "
        f"{'yes' if aligned else 'no, FAILS'}; moving away ({int(_one(run.away))} "
        f"samples): max |F| = {_one(run.worst_away):.3g} m/s² {_verdict(away_ok)}"
    )
    return Check(bool(run.c2()[0]), reason)


def check_c3(inequality: dict[str, float]) -> Check:
    """C3: the total force energy is bounded by the input energy (the L2 inequality).

    Parameters
    ----------
    inequality : dict
        From :func:`l2_inequality`.

    Returns
    -------
    Check
        The outcome (the margin judged with :func:`~safeteleop.law.projection.l2_gain.l2_holds`).
    """
    passed = bool(l2_holds(inequality["margin"], inequality["bound"]))
    reason = (
        f"∫|F|²dt = {inequality['force_energy']:.4g}, bound = {inequality['bound']:.4g}, "
        f"margin = {inequality['margin']:.4g}"
    )
    return Check(passed, reason)


def check_c4(run: RunCharacteristics, law: Law, c3: Check) -> Check:
    """C4: a bound over the trajectory, not one applied at every instant.

    Passes when the law guarantees the trajectory bound, C3 holds on the log, and the
    rendered force exceeds the static per-instant bound ``‖x2d‖/k`` at some sample: the
    force drew on the trajectory's budget (the storage or the tank). A law that never
    renders more than ``‖x2d‖/k`` bounds each instant on its own, and fails.

    Parameters
    ----------
    run : RunCharacteristics
        The statistics of one log (:func:`run_characteristics`, with the law's ``k``).
    law : Law
        Its force law (whether it guarantees the L2 inequality).
    c3 : Check
        The outcome of C3 on the same log.

    Returns
    -------
    Check
        The outcome.
    """
    if not law.guaranteed:
        return Check(False, "no trajectory bound: the law guarantees no L2 inequality")
    if not c3.passed:
        return Check(False, "the trajectory bound does not hold on this log (C3 fails)")
    above, without = int(_one(run.above)), int(_one(run.above_without_input))
    reason = (
        f"the rendered |F| exceeds the static |x2d|/k at {above} samples "
        f"({without} of them with x2d = 0"
        + (f"; elsewhere at most {_one(run.above_ratio):.3g} times it" if above > without else "")
        + "), the trajectory bound holding"
    )
    return Check(bool(run.c4(law.guaranteed, np.array([c3.passed]))[0]), reason)


def check_all(run: SimulationResult, law: Law, barriers: Sequence[Barrier]) -> dict[str, Check]:
    """Return C1–C4 of one log flown with ``law`` among ``barriers``.

    Parameters
    ----------
    run : SimulationResult
        The log.
    law : Law
        Its force law (``k``, the storage scale, ``E0``, whether it is guaranteed).
    barriers : sequence of Barrier
        The obstacles.

    Returns
    -------
    dict
        ``{"C1": Check, "C2": …, "C3": …, "C4": …}``.
    """
    stats_ = run_characteristics(run, barriers, law.k)
    c3 = check_c3(l2_inequality(run, law.k, law.storage_scale(run.dt), law.E0))
    return {
        "C1": check_c1(stats_),
        "C2": check_c2(stats_),
        "C3": c3,
        "C4": check_c4(stats_, law, c3),
    }
