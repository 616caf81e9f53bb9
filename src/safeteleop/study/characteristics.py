r"""The paper's checks on a log: the L2 inequality and the characteristics C1–C4 (Goal 2).

- **L2 inequality** (the guarantee): ``∫‖F‖²dt ≤ (1/k²)∫‖x2d‖²dt + (2/k)(V(0) + E(0))``,
  with the integrals over the held control-rate samples.
- **C1**: ``F = 0`` where ``F_ref = 0`` (far from obstacles) and when stationary.
- **C2**: ``F = 0`` when moving away (every barrier: ``ḣ ≥ 0`` and the command does
  not brake the retreat, so ``F_ref = 0`` provably), and ``|F|`` grows with the CBF's
  measure of closeness and approach speed ``|F_ref|`` (Spearman ρ > 0 at the 5 %
  level over the warned samples), in its direction (``Fᵀ F_ref ≥ 0``).
- **C3**: the L2 inequality holds.
- **C4**: the bound acts over the trajectory, not per instant: C3 holds while the
  force the method allows departs from the static bound ``‖x2d‖/k`` (it depends on
  the history, through the storage function or the tank).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from safeteleop.law.barriers import Barrier
from safeteleop.law.l2_gain import l2_bound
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
    """C1: no force without a reference force, and none when stationary.

    Parameters
    ----------
    run : SimulationResult
        The log.

    Returns
    -------
    Check
        The outcome.
    """
    F = _norms(run.F)
    quiet = _norms(run.F_ref) <= ZERO_FORCE
    still = (_norms(run.v) <= STATIONARY_SPEED) & (_norms(run.x2d) <= STATIONARY_SPEED)
    worst_quiet = float(F[quiet].max()) if quiet.any() else 0.0
    worst_still = float(F[still].max()) if still.any() else 0.0
    passed = worst_quiet <= ZERO_FORCE and worst_still <= ZERO_FORCE
    reason = (f"max |F| = {worst_quiet:.3g} m/s² over {int(quiet.sum())} samples with F_ref = 0, "
              f"{worst_still:.3g} over {int(still.sum())} stationary samples")
    return Check(passed, reason)


def _approach_rates(barriers: Sequence[Barrier], p: np.ndarray,
                    x: np.ndarray) -> np.ndarray:
    """Return ``∇h_iᵀ x`` for every sample and barrier, ``(n, nb)``."""
    return np.stack([np.sum(b.gradient(p) * x, axis=-1) for b in barriers], axis=-1)


def check_c2(run: SimulationResult, barriers: Sequence[Barrier]) -> Check:
    """C2: zero force when moving away; the force follows closeness and approach speed.

    Parameters
    ----------
    run : SimulationResult
        The log.
    barriers : sequence of Barrier
        The obstacles.

    Returns
    -------
    Check
        The outcome.
    """
    rate = _approach_rates(barriers, run.p, run.v)
    commanded = _approach_rates(barriers, run.p, run.x2d)
    away = np.all((rate >= 0.0) & (commanded >= rate) & (run.h >= 0.0), axis=1)
    F = _norms(run.F)
    F_ref = _norms(run.F_ref)
    worst_away = float(F[away].max()) if away.any() else 0.0
    warned = F_ref > ZERO_FORCE
    if warned.sum() >= 3 and np.ptp(F[warned]) > 0 and np.ptp(F_ref[warned]) > 0:
        test = stats.spearmanr(F[warned], F_ref[warned])
        rho, p_value = float(test.statistic), float(test.pvalue)
    else:
        rho, p_value = (1.0, 0.0) if warned.sum() < 3 else (0.0, 1.0)
    grows = rho > 0.0 and p_value < 0.05
    aligned = bool(np.all(np.sum(run.F * run.F_ref, axis=-1)[warned] >= -ZERO_FORCE))
    passed = worst_away <= ZERO_FORCE and grows and aligned
    reason = (f"max |F| = {worst_away:.3g} m/s² over {int(away.sum())} samples moving away; "
              f"Spearman rho(|F|, |F_ref|) = {rho:.2f} (p = {p_value:.2g}) over "
              f"{int(warned.sum())} warned samples; F along F_ref: {'yes' if aligned else 'no'}")
    return Check(passed, reason)


def check_c3(inequality: dict[str, float]) -> Check:
    """C3: the total force energy is bounded by the input energy (the L2 inequality).

    Parameters
    ----------
    inequality : dict
        From :func:`l2_inequality`.

    Returns
    -------
    Check
        The outcome.
    """
    tolerance = 1e-9 * max(1.0, inequality["bound"])
    passed = inequality["margin"] >= -tolerance
    reason = (f"∫|F|²dt = {inequality['force_energy']:.4g}, bound = {inequality['bound']:.4g}, "
              f"margin = {inequality['margin']:.4g}")
    return Check(passed, reason)


def allowed_force(run: SimulationResult, law: Law) -> np.ndarray:
    """Return the largest force norm each step of ``run`` allowed (m/s²; ``inf``: no bound).

    It is the law's own (:meth:`~safeteleop.law.registry.Law.allowed_force`), with the
    tank as it was before each step.

    Parameters
    ----------
    run : SimulationResult
        The log.
    law : Law
        Its force law.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` allowed norms.
    """
    before = np.concatenate([[law.E0], run.energy[:-1]])
    return law.allowed_force(run.x2d, run.v, before, run.dt)


def check_c4(run: SimulationResult, allowed: np.ndarray, k: float, c3: Check) -> Check:
    """C4: a trajectory bound with memory, not a static per-instant one.

    Passes when the trajectory bound holds (C3) and the force the method allows
    departs from the static, memoryless bound ``‖x2d‖/k`` — the allowance then
    depends on the history (the stored energy ``V`` or the tank ``E``).

    Parameters
    ----------
    run : SimulationResult
        The log.
    allowed : numpy.ndarray
        From :func:`allowed_force`.
    k : float
        The gain parameter.
    c3 : Check
        The outcome of C3 on the same log.

    Returns
    -------
    Check
        The outcome.
    """
    if not c3.passed or not np.all(np.isfinite(allowed)):
        return Check(False, "no trajectory bound holds (C3 fails)" if not c3.passed
                     else "no bound at all: the force is not limited")
    static = _norms(run.x2d) / k
    above = allowed > static * (1 + 1e-6) + ZERO_FORCE
    below = allowed < static * (1 - 1e-6) - ZERO_FORCE
    passed = bool(above.any() or below.any())
    reason = (f"the allowed |F| departs from the static |x2d|/k at {int(above.sum())} samples "
              f"above (braking or a charged tank) and {int(below.sum())} below; the "
              f"trajectory bound holds")
    return Check(passed, reason)
