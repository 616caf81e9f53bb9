"""An independent route to the linearised saturated push: fly it tick by tick.

The same structure as the batch simulator's kernel (the hand's exact ZOH per servo tick,
the felt force delayed by ``round(τ / servo_period)`` ticks, the law's force held over
the control period, the push felt with it and in the delayed reaction), but linear and
written without :mod:`safeteleop.study.linear`: its closed-loop matrix must reproduce
this flight, and its boundary must be where this flight's envelope stops decaying.
"""

import numpy as np
from scipy.linalg import expm

from safeteleop.loop.operator import OperatorModel

#: The hands the linear model is checked on: the paper's and three with fractional delays.
HANDS = {
    "paper": OperatorModel(),
    "issue": OperatorModel(0.552, 3.74, 366.0, 0.097, 0.223),  # τ = 4.46 periods
    "extra": OperatorModel(0.80, 5.0, 250.0, 0.12, 0.137),  # τ = 2.74 periods
    "light": OperatorModel(0.40, 8.0, 200.0, 0.08, 0.171),  # τ = 3.42 periods
}
#: Their boundaries (c_F γ_h / k), to 4 decimals: by an independent re-derivation, and
#: for the last hand the model's own.
BOUNDARIES = {
    ("paper", "operator"): 1.0605,
    ("paper", "shared"): 1.0186,
    ("issue", "operator"): 1.6106,
    ("issue", "shared"): 1.6109,
    ("extra", "operator"): 1.4807,
    ("extra", "shared"): 1.2278,
    # The model's own (the tick flight below checks them independently, to ±0.5 %).
    ("light", "operator"): 1.1040,
    ("light", "shared"): 1.0477,
}


def fly_ticks(
    force_scale: float,
    hand: OperatorModel,
    push_n: np.ndarray,
    *,
    velocity_gain: float,
    k: float,
    servo_period: float,
    ticks_per_period: int,
    authority: str,
) -> np.ndarray:
    """Return ``Δx2d`` at each control instant of the pushed linear loop, m/s."""
    M, B, K = hand.mass_kg, hand.damping_ns_per_m, hand.stiffness_n_per_m
    exact = expm(np.array([[0, 1, 0], [-K / M, -B / M, 1 / M], [0, 0, 0]]) * servo_period)
    phi, gamma = exact[:2, :2], exact[:2, 2]
    delay = int(np.rint(hand.reaction_delay_s / servo_period))
    reaction = K * hand.reaction_gain_m_per_n
    steps = push_n.shape[0] // ticks_per_period
    felt = np.zeros(steps * ticks_per_period)
    z = np.zeros(2)
    x2d = np.zeros(steps)
    last = 0.0
    for i in range(steps):
        x2d[i] = velocity_gain * z[0]
        F = -x2d[i] / k if authority == "shared" else -(x2d[i] + last) / (2.0 * k)
        last = x2d[i]
        for j in range(ticks_per_period):
            t = i * ticks_per_period + j
            felt[t] = force_scale * F + push_n[t]
            then = felt[t - delay] if t >= delay else 0.0
            z = phi @ z + gamma * (felt[t] + reaction * then)
    return x2d


def envelope_factor(x2d: np.ndarray, skip: int, window: int) -> float:
    """Return the per-period factor of the RMS envelope of ``x2d[skip:]`` (a log-linear fit)."""
    late = x2d[skip:]
    late = late[: late.size // window * window]
    rms = np.sqrt((late.reshape(-1, window) ** 2).mean(axis=1))
    slope = np.polyfit(np.arange(rms.size) * window, np.log(rms), 1)[0]
    return float(np.exp(slope))
