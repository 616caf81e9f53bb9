r"""The stability probe: the closed loop's response to a finite-energy push on the stylus.

Every operator of a population flies twice with :func:`~.simulator.simulate_batch`, the
same in all but a push (:class:`~safeteleop.loop.operator.Nudge`); the difference of the
two flights' commands is the loop's response to the push alone. Its energy over growing
horizons gives the empirical gain from the push to the command.

**The verdict** is the envelope's growth rate. After the push the flight is cut into
windows of ``window_s`` (2 s: at least three periods of the oscillation at the boundary,
1.6–4.6 Hz for the hands studied); in each, the RMS about the window's own mean (a lasting
offset is not an oscillation) of the response and of each flight's own command. A
straight line is fitted to ``log RMS`` against time over the *late half* of the windows
(the nonlinear start — the approach's own ringing, a UAV still closing on the obstacle —
is left out; windows at round-off, below ``1e-9`` of the largest, too): its slope ``σ``
(1/s) is ``ln ρ / dt`` of a linear loop, ``ρ`` its spectral radius. A loop is *lasting*
(unstable) when ``σ ≥ −sigma_tol`` for the response **or for either flight**: a limit
cycle gives ``σ ≈ 0``, and on a cycle the pushed flight can fall back onto the quiet
flight's orbit, phase included, so that the response decays although both flights
shake. Measured against the exact linear model (:mod:`safeteleop.study.linear`) on 432
probe flights of three hands, both authorities and pushes of 0.05 and 0.5 N, this rule
agrees on every loop outside a band of ``sigma_tol / s_h`` below the boundary (``s_h =
dσ/dε``, 1.8–2.8 /s: −0.2 % to −0.3 % of the number at the default tolerance) with 100 s
after the push, and on 402 of 414 with 60 s (docs/stability.md). A shorter flight
resolves less: the fit over a span ``T`` separates rates of about ``0.25/T``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from safeteleop import validation
from safeteleop.law.cbf.barriers import Barrier
from safeteleop.law.registry import Law
from safeteleop.loop.batch.simulator import BatchResult, simulate_batch
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.operator import Nudge
from safeteleop.loop.population import OperatorPopulation
from safeteleop.validation import FloatArray

#: The decay rate at and above which a loop is lasting (unstable), 1/s.
SIGMA_TOL = 0.005
#: The windows whose RMS is below this share of the largest are round-off, not fitted.
ROUND_OFF = 1e-9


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
    growth_rate : numpy.ndarray
        ``σ``, 1/s: the largest fitted envelope rate of the response and the two flights
        (see the module docstring; ``-inf`` where all three are at round-off, NaN where
        the response is not finite).
    decay : numpy.ndarray
        ``exp(σ · window_s)``: the factor by which the envelope changes from one window to
        the next (< 1 dies out, ≈ 1 persists, > 1 grows; 0 at round-off).
    diverging : numpy.ndarray
        ``σ ≥ −sigma_tol``: an oscillation or a growth that does not die out (a lasting
        offset is not one, nor round-off), or the response is not finite.
    collided : numpy.ndarray
        Either flight's airframe went into an obstacle (kept out of stability statistics).
    small_gain : numpy.ndarray
        ``c_F γ_h / k`` of each operator.
    window_s : float
        The windows' length, s.
    """

    runs: BatchResult
    nudge_energy: float
    horizons_s: FloatArray
    response_energy: FloatArray
    empirical_gain: FloatArray
    growth_rate: FloatArray
    decay: FloatArray
    diverging: np.ndarray
    collided: np.ndarray
    small_gain: FloatArray
    window_s: float


def envelope_rate(swing: FloatArray, centres_s: FloatArray, late: float = 0.5) -> FloatArray:
    """Return the slope of ``log RMS`` over the late windows of each row, 1/s.

    Parameters
    ----------
    swing : numpy.ndarray
        ``(N, W)`` each signal's mean square about its mean in each window (``W ≥ 2``).
    centres_s : numpy.ndarray
        ``(W,)`` the windows' centres, s.
    late : float
        The share of the windows, the last ones, that the fit uses.

    Returns
    -------
    numpy.ndarray
        ``(N,)`` least-squares slopes of ``½ log swing`` against time over the late
        windows above round-off; ``-inf`` where fewer than two are (the signal died out),
        NaN where a window is not finite.
    """
    W = swing.shape[1]
    first = min(W - 2, int(np.floor((1.0 - late) * W)))
    late_swing = swing[:, first:]
    t = np.asarray(centres_s, dtype=np.float64)[first:]
    with np.errstate(invalid="ignore"):
        largest = np.max(np.where(np.isfinite(swing), swing, 0.0), axis=1, keepdims=True)
        used = np.isfinite(late_swing) & (late_swing > (ROUND_OFF**2) * largest)
    count = used.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.where(used, 0.5 * np.log(np.where(used, late_swing, 1.0)), 0.0)
        t_mean = (used * t).sum(axis=1) / count
        y_mean = y.sum(axis=1) / count
        dt_ = np.where(used, t - t_mean[:, None], 0.0)
        slope = (dt_ * (y - y_mean[:, None])).sum(axis=1) / (dt_**2).sum(axis=1)
    slope = np.where(count >= 2, slope, -np.inf)
    return np.where(np.isfinite(swing).all(axis=1), slope, np.nan)


def stability_probe(
    law: Law,
    barriers: Sequence[Barrier],
    population: OperatorPopulation,
    device: DeviceProfile,
    duration: float,
    *,
    nudge: Nudge,
    dt: float,
    window_s: float = 2.0,
    sigma_tol: float = SIGMA_TOL,
    observe: Callable[[int, dict[str, FloatArray]], None] | None = None,
    **options: object,
) -> ProbeResult:
    """Measure the closed loop's response to a finite-energy push on the stylus.

    Every operator flies twice, the same in all but the push (paired: the same hand,
    plan, network and start), and the difference of the two flights' commands is the
    loop's response to the push alone: in a loop that is stable about its trajectory
    it dies out and its energy over growing horizons converges (the empirical gain
    from the push to the command), in one that is not it persists or grows. The verdict
    is the envelopes' growth rate over the late half of the flight (module docstring);
    the criterion needs no speed bound, so it sees instability on every plant.

    Parameters
    ----------
    law, barriers, population, device, duration
        As for :func:`~.simulator.simulate_batch`.
    nudge : Nudge
        The push (it must end four windows before ``duration``).
    dt : float
        Control period, s.
    window_s : float
        Length of the windows after the push, s.
    sigma_tol : float
        The growth rate at and above which a loop is lasting, 1/s (default 0.005).
    observe : callable, optional
        As for :func:`~.simulator.simulate_batch`, with the signals of both flights
        (``0 … N−1`` quiet, ``N … 2N−1`` pushed).
    **options
        Further keywords of :func:`~.simulator.simulate_batch` (``K``, ``start_position``,
        ``channel``, …).

    Returns
    -------
    ProbeResult
        The response energies, gains, rates and verdicts.
    """
    validation.positive("window_s", window_s)
    validation.positive("sigma_tol", sigma_tol)
    N = population.size
    end = nudge.start_s + nudge.duration_s
    windows = int(np.floor((duration - end) / window_s + 1e-9))
    if windows < 4:
        raise ValueError(
            f"the flight ({duration:g} s) must last at least four windows of "
            f"{window_s:g} s after the nudge ends ({end:g} s)"
        )
    both = population.select(np.concatenate([np.arange(N), np.arange(N)]))
    streams = np.asarray(options.pop("loops", np.arange(N)), dtype=np.int64)
    # Per slot (during the push, then each window), per signal (the response, the quiet
    # flight's command, the pushed flight's): its energy (the response's, for the gain),
    # and its sums about the slot's first sample (shifted: a signal held at 0.5 m/s has a
    # swing of exactly 0, not the round-off of 0.25 − 0.25), for the swing about the mean.
    energy = np.zeros((3, N, windows + 1))
    first = np.zeros((3, N, windows + 1, population.dim))
    shifted_sq = np.zeros((3, N, windows + 1))
    shifted = np.zeros((3, N, windows + 1, population.dim))
    count = np.zeros(windows + 1)

    def respond(i: int, signals: dict[str, FloatArray]) -> None:
        if observe is not None:
            observe(i, signals)
        t = i * dt
        slot = 0 if t < end else 1 + int((t - end) // window_s)
        if slot <= windows:
            quiet, pushed = signals["x2d"][:N], signals["x2d"][N:]
            for which, signal in enumerate((pushed - quiet, quiet, pushed)):
                energy[which, :, slot] += np.einsum("ij,ij->i", signal, signal) * dt
                if count[slot] == 0:
                    first[which, :, slot] = signal
                offset = signal - first[which, :, slot]
                shifted_sq[which, :, slot] += np.einsum("ij,ij->i", offset, offset)
                shifted[which, :, slot] += offset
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
    cumulative = np.cumsum(energy[0], axis=1)
    # Each window's mean square about its mean: a lasting offset (the UAV displaced for
    # good, so the obstacle's force differs for good) is not an instability.
    samples = np.maximum(count, 1.0)
    mean_sq = np.einsum("snwj,snwj->snw", shifted, shifted) / samples**2
    swing = np.maximum(shifted_sq / samples - mean_sq, 0.0)[:, :, 1:]
    centres = end + (np.arange(windows) + 0.5) * window_s
    rates = np.stack([envelope_rate(signal, centres) for signal in swing])
    # NaN: a window was not finite (the response blew up); −inf: died out to round-off.
    response_finite = ~np.isnan(rates[0])
    largest = np.max(np.where(np.isnan(rates), -np.inf, rates), axis=0)
    rate = np.where(response_finite, largest, np.nan)
    with np.errstate(over="ignore"):
        decay = np.exp(rate * window_s)
    return ProbeResult(
        runs=runs,
        nudge_energy=nudge.energy,
        horizons_s=np.asarray(end + np.arange(windows + 1) * window_s, dtype=np.float64),
        response_energy=cumulative,
        empirical_gain=np.sqrt(cumulative[:, -1] / nudge.energy),
        growth_rate=rate,
        decay=decay,
        diverging=~response_finite | (rate >= -sigma_tol),
        collided=runs.collided[:N] | runs.collided[N:],
        small_gain=runs.small_gain[:N],
        window_s=window_s,
    )
