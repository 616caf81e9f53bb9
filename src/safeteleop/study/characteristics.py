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
  generated." Over the warned samples (``F_ref ≠ 0``), ``|F|`` grows with closeness
  ``−h`` *and* with approach speed ``−ḣ = −∇hᵀv`` of the nearest obstacle (Spearman
  ρ > 0 at the 5 % level, each), in the direction of ``F_ref``; and ``F = 0`` while
  moving away from every obstacle.
- **C3** — "The total amount of force received by the user should be bounded and
  approximately proportional for bounded inputs": the L2 inequality
  ``∫‖F‖²dt ≤ (1/k²)∫‖x2d‖²dt + (2/k)(V(0) + E(0))`` holds, up to a rounding tolerance
  relative to the bound (:func:`~safeteleop.law.l2_gain.l2_holds`).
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

from safeteleop.law.barriers import Barrier
from safeteleop.law.l2_gain import l2_bound, l2_holds
from safeteleop.law.registry import Law
from safeteleop.law.storage import storage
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


def l2_inequality(run: SimulationResult, k: float, k_v: float,
                  E0: float = 0.0) -> dict[str, float]:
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
    return {"force_energy": force_energy, "input_energy": input_energy, "bound": bound,
            "margin": bound - force_energy}


def _norms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(x * x, axis=-1))


def check_c1(run: SimulationResult) -> Check:
    """C1: no force where the CBF asks for none, and none while stationary.

    Parameters
    ----------
    run : SimulationResult
        The log.

    Returns
    -------
    Check
        The outcome; its reason gives both parts.
    """
    F = _norms(run.F)
    quiet = _norms(run.F_ref) <= ZERO_FORCE
    still = (_norms(run.v) <= STATIONARY_SPEED) & (_norms(run.x2d) <= STATIONARY_SPEED)
    worst_quiet = float(F[quiet].max()) if quiet.any() else 0.0
    worst_still = float(F[still].max()) if still.any() else 0.0
    far_ok, still_ok = worst_quiet <= ZERO_FORCE, worst_still <= ZERO_FORCE
    reason = (f"far (F_ref = 0, {int(quiet.sum())} samples): max |F| = {worst_quiet:.3g} m/s² "
              f"{'ok' if far_ok else 'FAILS'}; stationary with zero command "
              f"({int(still.sum())} samples): max |F| = {worst_still:.3g} "
              f"{'ok' if still_ok else 'FAILS'}")
    return Check(far_ok and still_ok, reason)


def _approach_rates(barriers: Sequence[Barrier], p: np.ndarray,
                    x: np.ndarray) -> np.ndarray:
    """Return ``∇h_iᵀ x`` for every sample and barrier, ``(n, nb)``."""
    return np.stack([np.sum(b.gradient(p) * x, axis=-1) for b in barriers], axis=-1)


def _grows(force: np.ndarray, variable: np.ndarray) -> tuple[bool, str]:
    """Return whether ``force`` grows with ``variable`` (Spearman ρ > 0, p < 0.05)."""
    if np.ptp(force) == 0 or np.ptp(variable) == 0:
        return False, "rho undefined (a constant)"
    test = stats.spearmanr(force, variable)
    rho, p_value = float(test.statistic), float(test.pvalue)
    return rho > 0.0 and p_value < 0.05, f"rho = {rho:.2f} (p = {p_value:.2g})"


def check_c2(run: SimulationResult, barriers: Sequence[Barrier]) -> Check:
    """C2: the force grows with closeness and approach speed; none while moving away.

    Parameters
    ----------
    run : SimulationResult
        The log.
    barriers : sequence of Barrier
        The obstacles.

    Returns
    -------
    Check
        The outcome; its reason gives every part.
    """
    rate = _approach_rates(barriers, run.p, run.v)
    commanded = _approach_rates(barriers, run.p, run.x2d)
    away = np.all((rate >= 0.0) & (commanded >= rate) & (run.h >= 0.0), axis=1)
    F = _norms(run.F)
    worst_away = float(F[away].max()) if away.any() else 0.0
    away_ok = worst_away <= ZERO_FORCE
    warned = _norms(run.F_ref) > ZERO_FORCE
    nearest = np.argmin(run.h, axis=1)
    rows = np.arange(len(nearest))
    closeness = -run.h[rows, nearest]
    approach_speed = -rate[rows, nearest]
    if warned.sum() < 3:
        close_ok = speed_ok = True
        close_text = speed_text = f"vacuous ({int(warned.sum())} warned samples)"
    else:
        close_ok, close_text = _grows(F[warned], closeness[warned])
        speed_ok, speed_text = _grows(F[warned], approach_speed[warned])
    aligned = bool(np.all(np.sum(run.F * run.F_ref, axis=-1)[warned] >= -ZERO_FORCE))
    reason = (f"over {int(warned.sum())} warned samples |F| against closeness -h: "
              f"{close_text} {'ok' if close_ok else 'FAILS'}, against approach speed -dh/dt: "
              f"{speed_text} {'ok' if speed_ok else 'FAILS'}; F along F_ref: "
              f"{'yes' if aligned else 'no, FAILS'}; moving away ({int(away.sum())} samples): "
              f"max |F| = {worst_away:.3g} m/s² {'ok' if away_ok else 'FAILS'}")
    return Check(away_ok and close_ok and speed_ok and aligned, reason)


def check_c3(inequality: dict[str, float]) -> Check:
    """C3: the total force energy is bounded by the input energy (the L2 inequality).

    Parameters
    ----------
    inequality : dict
        From :func:`l2_inequality`.

    Returns
    -------
    Check
        The outcome (the margin judged with :func:`~safeteleop.law.l2_gain.l2_holds`).
    """
    passed = bool(l2_holds(inequality["margin"], inequality["bound"]))
    reason = (f"∫|F|²dt = {inequality['force_energy']:.4g}, bound = {inequality['bound']:.4g}, "
              f"margin = {inequality['margin']:.4g}")
    return Check(passed, reason)


def check_c4(run: SimulationResult, law: Law, c3: Check) -> Check:
    """C4: a bound over the trajectory, not one applied at every instant.

    Passes when the law guarantees the trajectory bound, C3 holds on the log, and the
    rendered force exceeds the static per-instant bound ``‖x2d‖/k`` at some sample: the
    force drew on the trajectory's budget (the storage or the tank). A law that never
    renders more than ``‖x2d‖/k`` bounds each instant on its own, and fails.

    Parameters
    ----------
    run : SimulationResult
        The log.
    law : Law
        Its force law (whether it guarantees the L2 inequality, and its ``k``).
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
    F = _norms(run.F)
    static = _norms(run.x2d) / law.k
    above = F > static * (1 + 1e-6) + ZERO_FORCE
    without_input = above & (static <= ZERO_FORCE)
    with_input = above & ~without_input
    ratio = float(np.max(F[with_input] / static[with_input])) if with_input.any() else 0.0
    reason = (f"the rendered |F| exceeds the static |x2d|/k at {int(above.sum())} samples "
              f"({int(without_input.sum())} of them with x2d = 0"
              + (f"; elsewhere at most {ratio:.3g} times it" if with_input.any() else "")
              + "), the trajectory bound holding")
    return Check(bool(above.any()), reason)
