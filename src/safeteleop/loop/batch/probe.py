r"""The stability probe: the closed loop's response to a finite-energy push on the stylus.

Every operator of a population flies twice with :func:`~.simulator.simulate_batch`, the
same in all but a push (:class:`~safeteleop.loop.operator.Nudge`); the difference of the
two flights' commands is the loop's response to the push alone. Its energy over growing
horizons gives the empirical gain from the push to the command, and the window-to-window
factor of its energy (:func:`decay_factor`) whether it dies out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from safeteleop import validation
from safeteleop.law.cbf.barriers import Barrier
from safeteleop.law.registry import Law
from safeteleop.loop.batch.simulator import BatchResult, simulate_batch
from safeteleop.loop.device import (
    DeviceProfile,
)
from safeteleop.loop.operator import (
    Nudge,
)
from safeteleop.loop.population import OperatorPopulation
from safeteleop.validation import FloatArray


@dataclass
class ProbeResult:
    """What :func:`stability_probe` measured, per operator (arrays ``(N,)`` unless noted).

    Attributes
    ----------
    runs : BatchResult
        Both flights of every operator: loops ``0 … N−1`` without the nudge, ``N … 2N−1``
        with it.
    nudge_energy : float
        ``∫‖w‖² dt`` of the push, N² s.
    horizons_s : numpy.ndarray
        ``(H,)`` ends of the growing horizons: the push's end, then every window.
    response_energy : numpy.ndarray
        ``(N, H)`` ``∫_0^T ‖Δx2d‖² dt`` up to each horizon, (m/s)² s: ``Δx2d`` is the pushed
        flight's command minus the quiet one's.
    empirical_gain : numpy.ndarray
        ``√(response energy / nudge energy)`` over the whole flight, (m/s)/N.
    decay : numpy.ndarray
        The factor by which the response's energy about its window mean changes from one
        window to the next after the push (:func:`decay_factor`; < 1 dies out, ≈ 1
        persists, > 1 grows; 0 where it has died out to round-off).
    diverging : numpy.ndarray
        ``decay ≥ decay_tol``: an oscillation or a growth that does not die out (a lasting
        offset is not one, nor round-off), or the response is not finite.
    collided : numpy.ndarray
        Either flight's airframe went into an obstacle (kept out of stability statistics).
    small_gain : numpy.ndarray
        ``c_F γ_h / k`` of each operator.
    """

    runs: BatchResult
    nudge_energy: float
    horizons_s: FloatArray
    response_energy: FloatArray
    empirical_gain: FloatArray
    decay: FloatArray
    diverging: np.ndarray
    collided: np.ndarray
    small_gain: FloatArray


def decay_factor(swing: FloatArray, total: FloatArray) -> FloatArray:
    """Return the window-to-window factor of a response's energy.

    The mean energy of the later half of the windows over that of the earlier half, to
    the power one over the windows between the halves' centres: for a response that
    dies out geometrically its factor per window, and ≈ 1 for one that persists (an
    oscillation whose energy swings from window to window is averaged over each half).

    Parameters
    ----------
    swing : numpy.ndarray
        ``(N, W)`` energy of each response about its mean in ``W ≥ 2`` windows.
    total : numpy.ndarray
        ``(N,)`` each response's whole energy: a later half below ``1e-9`` of it is
        round-off, a response that has died out (factor 0).

    Returns
    -------
    numpy.ndarray
        The factor, ``(N,)``.
    """
    half = swing.shape[1] // 2
    early = swing[:, :half].mean(axis=1)
    late = swing[:, swing.shape[1] - half :].mean(axis=1)
    distance = swing.shape[1] - half
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = (late / early) ** (1.0 / distance)
    return np.where(late <= 1e-9 * total, 0.0, factor)


def stability_probe(
    law: Law,
    barriers: Sequence[Barrier],
    population: OperatorPopulation,
    device: DeviceProfile,
    duration: float,
    *,
    nudge: Nudge,
    dt: float,
    window_s: float = 1.0,
    decay_tol: float = 0.9,
    observe: Callable[[int, dict[str, FloatArray]], None] | None = None,
    **options: object,
) -> ProbeResult:
    """Measure the closed loop's response to a finite-energy push on the stylus.

    Every operator flies twice, the same in all but the push (paired: the same hand,
    plan, network and start), and the difference of the two flights' commands is the
    loop's response to the push alone: in a loop that is stable about its trajectory
    it dies out and its energy over growing horizons converges (the empirical gain
    from the push to the command), in one that is not it persists or grows. The
    criterion needs no speed bound, so it sees instability on every plant.

    Parameters
    ----------
    law, barriers, population, device, duration
        As for :func:`simulate_batch`.
    nudge : Nudge
        The push (it must end before ``duration − window_s``).
    dt : float
        Control period, s.
    window_s : float
        Length of the windows after the push, s.
    decay_tol : float
        The window-to-window factor of the response's energy at and above which it is
        diverging (default 0.9: it falls by less than 10 % a window). Near the stability
        boundary a stable loop's response decays slowly, so a finite flight places the
        boundary a little early; the factor itself is continuous across it.
    observe : callable, optional
        As for :func:`simulate_batch`, with the signals of both flights (``0 … N−1``
        quiet, ``N … 2N−1`` pushed).
    **options
        Further keywords of :func:`simulate_batch` (``K``, ``start_position``, ``channel``, …).

    Returns
    -------
    ProbeResult
        The response energies, gains and verdicts.
    """
    validation.positive("window_s", window_s)
    validation.positive("decay_tol", decay_tol)
    N = population.size
    end = nudge.start_s + nudge.duration_s
    windows = int(np.floor((duration - end) / window_s + 1e-9))
    if windows < 2:
        raise ValueError(
            f"the flight ({duration:g} s) must last at least two windows of "
            f"{window_s:g} s after the nudge ends ({end:g} s)"
        )
    both = population.select(np.concatenate([np.arange(N), np.arange(N)]))
    streams = np.asarray(options.pop("loops", np.arange(N)), dtype=np.int64)
    # Per slot (during the push, then each window): the response's energy, its sum and
    # its sample count, for the energy about each window's mean.
    energy = np.zeros((N, windows + 1))
    total = np.zeros((N, windows + 1, population.dim))
    count = np.zeros(windows + 1)

    def respond(i: int, signals: dict[str, FloatArray]) -> None:
        if observe is not None:
            observe(i, signals)
        t = i * dt
        slot = 0 if t < end else 1 + int((t - end) // window_s)
        if slot <= windows:
            difference = signals["x2d"][N:] - signals["x2d"][:N]
            energy[:, slot] += np.einsum("ij,ij->i", difference, difference) * dt
            total[:, slot] += difference
            count[slot] += 1

    runs = simulate_batch(
        law,
        barriers,
        both,
        device,
        duration,
        dt=dt,
        nudge=nudge,
        pushed=np.arange(2 * N) >= N,
        observe=respond,
        loops=np.concatenate([streams, streams]),
        **options,  # type: ignore[arg-type]
    )
    cumulative = np.cumsum(energy, axis=1)
    # The energy about each window's mean: a lasting offset (the UAV displaced for good,
    # so the obstacle's force differs for good) is not an instability, an oscillation or
    # a growth is.
    mean_sq = np.einsum("nwj,nwj->nw", total, total) / np.maximum(count, 1.0)
    swing = np.maximum(energy - mean_sq * dt, 0.0)
    decay = decay_factor(swing[:, 1:], cumulative[:, -1])
    last = swing[:, -1]
    return ProbeResult(
        runs=runs,
        nudge_energy=nudge.energy,
        horizons_s=np.asarray(end + np.arange(windows + 1) * window_s, dtype=np.float64),
        response_energy=cumulative,
        empirical_gain=np.sqrt(cumulative[:, -1] / nudge.energy),
        decay=decay,
        diverging=(decay >= decay_tol) | ~np.isfinite(last),
        collided=runs.collided[:N] | runs.collided[N:],
        small_gain=runs.small_gain[:N],
    )
