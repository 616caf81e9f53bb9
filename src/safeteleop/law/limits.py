r"""The feasibility limits of the force laws, each once, with the reason it holds.

Every check of these limits — the projections' arguments, the generators' constructors,
the one-sample fast path, the command line's flags, the configuration files — reads them
from :data:`LIMITS`, and the documentation's table of limits is generated from it.

The storage ratio ``ρ = k·k_v/dt`` decides whether a projection's ball is non-empty for
every state (paper §III-C, §III-D): with ``V̇ = (k_v/dt)vᵀ(x2d − v)`` the ball's radius² is
a quadratic form in ``(x2d, v)`` that is positive semi-definite exactly when ``ρ`` lies in
the interval below; the paper's ``k_v = dt/(2k)`` gives ``ρ = 1/2``, inside every one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.projection.storage import EnergyRate


@dataclass(frozen=True)
class Limit:
    """One feasibility limit: a closed interval of a quantity and why it holds.

    Parameters
    ----------
    quantity : str
        What is limited, as it is written in an error message (``k*k_v/dt``).
    minimum, maximum : float or None
        The interval's ends (None: unbounded on that side); both inclusive.
    reason : str
        Why (the theorem or the engineering choice), one sentence.
    """

    quantity: str
    minimum: float | None
    maximum: float | None
    reason: str


#: Relative rounding allowed at a limit's end (a ratio computed as ``k·k_v/dt`` of the
#: paper's ``k_v = dt/(2k)`` may land a few ulps beyond it).
ROUNDING = 1e-12
#: The largest magnitude of a law parameter, a configuration value or a flag.
LARGEST = 1e6
#: The largest magnitude of a kernel input that is not out of range.
MAX_INPUT = 1e150
#: The shortest and the longest control period, s.
PERIOD_S = (1e-4, 1.0)
#: The smallest gain parameter ``k`` of a projection.
SMALLEST_GAIN = 1e-6
#: The fastest velocity command a generator sends by default, m/s: above the default
#: device's (the Touch preset's) largest command, 1.80 m/s at a corner of its workspace in
#: the plane and 1.92 m/s in 3-D. A loop with a device passes the device's own.
COMMAND_LIMIT = 2.0

#: Every limit, by name.
LIMITS: dict[str, Limit] = {
    "passivity ratio (paper rate)": Limit(
        "k*k_v/dt",
        0.0,
        1.0,
        "The passivity ball ‖F − x2d/(2k)‖² ≤ ‖x2d‖²/(4k²) − V̇/k is non-empty for every "
        "state iff 0 ≤ k·k_v/dt ≤ 1 (paper §III-C).",
    ),
    "passivity ratio (sampled rate)": Limit(
        "k*k_v/dt",
        0.0,
        0.5,
        "With ΔV/dt in place of V̇ the radius² is ‖x2d‖²(1/(4k²) − k_v/(2k·dt)) + "
        "k_v‖v‖²/(2k·dt), non-negative for every state iff k·k_v/dt ≤ 1/2.",
    ),
    "L2 ratio (paper rate)": Limit(
        "k*k_v/dt",
        0.0,
        2.0,
        "The L2 ball (paper eq. (L2 gain sphere), corrected) has radius² "
        "(1/k²)(2kE/dt + ‖x2d‖² − 2ρ·vᵀx2d + 2ρ‖v‖²), ρ = k·k_v/dt, non-negative for every "
        "state iff 0 ≤ ρ ≤ 2 (the paper's own condition, which holds for the corrected "
        "form only).",
    ),
    "L2 ratio (sampled rate)": Limit(
        "k*k_v/dt",
        0.0,
        1.0,
        "With ΔV/dt the radius² is (1/k²)(2kE/dt + (1 − ρ)‖x2d‖² + ρ‖v‖²), non-negative for "
        "every state iff 0 ≤ ρ ≤ 1.",
    ),
    "CBF gains": Limit(
        "k0, k1",
        0.0,
        LARGEST,
        "s² + k1·s + k0 must be Hurwitz for the second-order exponential CBF: both "
        "coefficients > 0 (strictly).",
    ),
    "parameter magnitude": Limit(
        "|value|",
        None,
        LARGEST,
        "A million metres, seconds, newtons or (m/s)² is far beyond any experiment, and it "
        "keeps every product the loop forms finite; the largest number a scenario, a sweep "
        "or a command-line flag may give.",
    ),
    "command speed": Limit(
        "|command|",
        0.0,
        COMMAND_LIMIT,
        "No velocity command is faster than the device can ask for (its largest "
        "displacement's command; the default is the Touch preset's): the filter's "
        "correction under shared autonomy is bounded with it, whatever state it is given "
        "(a bad state once made it command 900 m/s). A generator takes its device's limit "
        "as command_limit.",
    ),
    "control period": Limit(
        "dt",
        PERIOD_S[0],
        PERIOD_S[1],
        "A haptic teleoperation loop closes at 1 Hz to 10 kHz: a shorter period is below "
        "any servo tick, a longer one no longer a control loop (and the CBF's sampled "
        "theorems need dt·k1 ≤ 2).",
    ),
    "projection gain": Limit(
        "k",
        SMALLEST_GAIN,
        LARGEST,
        "The L2 gain from x2d to F is 1/k: below 1e-6 the force may reach a million times "
        "the command (m/s² per m/s), beyond 1e6 it is no cue at all.",
    ),
    "barrier size": Limit(
        "|offset|, |centre|, radius",
        None,
        LARGEST,
        "An obstacle a million metres away or across is no obstacle of a teleoperated UAV; "
        "the limit keeps every distance the kernels square finite.",
    ),
    "kernel input": Limit(
        "|p|, |v|, |x2d|, |E|",
        None,
        MAX_INPUT,
        "The compiled kernels square their inputs: beyond this a square overflows, so such "
        "a sample is out of range (zero force, counted as a fault), as a non-finite one is.",
    ),
}

#: The projections' storage-ratio limits, by projection and energy rate.
_RATIO = {
    ("passivity", EnergyRate.PAPER): LIMITS["passivity ratio (paper rate)"],
    ("passivity", EnergyRate.SAMPLED): LIMITS["passivity ratio (sampled rate)"],
    ("l2", EnergyRate.PAPER): LIMITS["L2 ratio (paper rate)"],
    ("l2", EnergyRate.SAMPLED): LIMITS["L2 ratio (sampled rate)"],
}


def ratio_limit(projection: str, energy_rate: EnergyRate) -> float:
    """Return the largest ``k·k_v/dt`` of a projection at an energy rate.

    Parameters
    ----------
    projection : {"passivity", "l2"}
        The passivity ball (also the passivity tank's) or the L2 ball.
    energy_rate : EnergyRate
        The storage rate the projection balances.

    Returns
    -------
    float
        The upper end of the interval (its lower end is 0).
    """
    maximum = _RATIO[(projection, EnergyRate.parse(energy_rate))].maximum
    assert maximum is not None
    return maximum


def within_ratio(projection: str, energy_rate: EnergyRate, ratio: float) -> bool:
    """Return whether the storage ratio ``k·k_v/dt`` is feasible (ends included).

    Parameters
    ----------
    projection, energy_rate
        As for :func:`ratio_limit`.
    ratio : float
        ``k·k_v/dt``.

    Returns
    -------
    bool
        Whether ``0 ≤ ratio ≤ limit`` (up to :data:`ROUNDING`).
    """
    return 0.0 <= ratio <= ratio_limit(projection, energy_rate) * (1.0 + ROUNDING)


def check_ratio(
    projection: str, energy_rate: EnergyRate, k: ArrayLike, k_v: ArrayLike, dt: ArrayLike
) -> None:
    """Raise unless ``k·k_v/dt`` is feasible for the projection (entrywise for arrays).

    Outside the interval the projection's ball is empty for some states.

    Parameters
    ----------
    projection, energy_rate
        As for :func:`ratio_limit`.
    k, k_v, dt : array_like
        The gain, the storage scale and the control period (s).

    Raises
    ------
    ValueError
        Naming the interval, the projection and the values.
    """
    rate = EnergyRate.parse(energy_rate)
    upper = ratio_limit(projection, rate)
    ratio = np.asarray(k) * np.asarray(k_v) / np.asarray(dt)
    if np.any(ratio < 0.0) or np.any(ratio > upper * (1.0 + ROUNDING)):
        name = "the L2 projection" if projection == "l2" else "the passivity projection"
        raise ValueError(
            f"k*k_v/dt must be in [0, {upper:g}] for {name} with energy_rate="
            f"{rate.value!r}, got k={k!r}, k_v={k_v!r}, dt={dt!r} (ratio {ratio!r})"
        )


def command_limit(value: float | None) -> float:
    """Return a generator's ``command_limit`` (m/s): ``value`` checked, or the default.

    Parameters
    ----------
    value : float or None
        The fastest command, m/s, in ``(0, LARGEST]``; None: :data:`COMMAND_LIMIT`.

    Returns
    -------
    float
        The limit.
    """
    if value is None:
        return COMMAND_LIMIT
    return validation.number("command_limit", value, 0.0, strict=True, maximum=LARGEST)


def period(dt: float) -> float:
    """Return the control period ``dt`` (s) checked against :data:`PERIOD_S`."""
    return validation.number("dt", dt, PERIOD_S[0], maximum=PERIOD_S[1])


def cbf_gains(K: Sequence[float]) -> tuple[float, float]:
    """Return the CBF gains ``(k0, k1)``: finite, > 0 and at most :data:`LARGEST`."""
    return validation.gains(K, maximum=LARGEST)
