r"""The linearised saturated push, exactly: a discrete-time model of the loop the simulator flies.

In a push held against the obstacle the L2 projection is saturated, ``F = −r n`` with
``n`` the barrier's (constant) normal, and the loop is linear about the push
(docs/theory/shared_autonomy.md §6). With ``E_max = 0`` and ``k_v = dt/(2k)`` both
energy rates give, to first order,

- operator authority (the UAV flies the command, ``v_i = x2d_{i−1}``):
  ``ΔF_i = −(Δx2d_i + Δx2d_{i−1}) / (2k)``;
- shared autonomy (the filter holds the UAV at the wall, ``v = v⁺ = 0``):
  ``ΔF_i = −Δx2d_i / k``;

the force computed at control instant ``i`` is held over the period ``[t_i, t_{i+1})``.
The hand moves under

.. math::  M \ddot d + B \dot d + K_h d = f(t) + K_h G_v f(t - \tau), \qquad f = c_F F,

and ``x2d = G d`` (the dead-zone is a shift along the push, so it does not change the
perturbation). The held force's delayed copy ``f(t − τ)`` switches *inside* a period
when ``τ`` is not a whole number of periods: writing ``τ = q·dt + s`` with
``0 ≤ s < dt``, over ``[t_i, t_i + s)`` the delayed input is ``f_{i−q−1}`` and over
``[t_i + s, t_{i+1})`` it is ``f_{i−q}``. The exact zero-order-hold map of one period is
therefore the product of two matrix exponentials (one per piece), and the state carries
the hand ``(d, ḋ)``, the last displacement (operator authority) and the held forces
``F_{i−1} … F_{i−q−1}``. No frequency grid and no rounding of ``τ`` to periods is
involved: the spectral radius of the closed-loop matrix decides stability.

**What the simulator flies.** The package integrates the hand at the servo rate (exact
ZOH per tick) and delays the felt force by ``round(τ / servo_period)`` whole ticks; the
device holds the law's force from the first tick of the period (a change of at most one
rate-limit step, 0.1 N for the Touch). Composing exact ticks under a held input is the
exact map over the union, so the model with ``τ`` rounded to servo ticks (the default)
reproduces the simulator's linear dynamics to round-off (tests/study/test_linear.py).

The boundary is reported as the small-gain number ``c_F γ_h / k`` with the package's own
``γ_h = G sup_ω |K_h G_v e^{−jωτ} + 1| / |K_h − Mω² + jBω|``
(:meth:`safeteleop.OperatorModel.l2_gain`, the continuous-time hand with the exact
``τ``), so it compares directly with the probe's numbers. It does not depend on ``k``:
the loop depends on ``c_F / k`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import expm

from safeteleop.law.authority import Authority
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.operator import GAIN_GRID, OperatorModel, expm_batch, peak_gains
from safeteleop.validation import FloatArray

__all__ = [
    "MAX_DELAY_S",
    "DelaySplit",
    "LinearBoundary",
    "closed_loop_matrix",
    "delay_split",
    "hand_segment",
    "linear_boundaries",
    "linear_boundary",
    "loop_transfer",
    "radius_table",
]

#: The longest reaction delay the model takes, s: a voluntary reaction is 0.1–0.5 s; 2 s
#: is already 40 periods of state at 20 Hz.
MAX_DELAY_S = 2.0


@dataclass(frozen=True)
class DelaySplit:
    """The reaction delay in control periods: ``τ = whole·dt + offset_s``.

    Attributes
    ----------
    whole : int
        ``q``, whole control periods.
    offset_s : float
        ``s``, the fractional part, s, ``0 ≤ s < dt``: where in the period the
        delayed force switches.
    delay_s : float
        The delay modelled, ``q·dt + s`` (``τ`` rounded to servo ticks where asked).
    """

    whole: int
    offset_s: float
    delay_s: float

    @property
    def history(self) -> int:
        """Held forces before this period's in the state: ``q + 1`` (``q`` where ``s = 0``)."""
        return self.whole + (1 if self.offset_s > 0.0 else 0)


def delay_split(delay_s: float, dt: float, servo_period: float | None = None) -> DelaySplit:
    """Split a reaction delay into whole control periods and an offset inside one.

    Parameters
    ----------
    delay_s : float
        ``τ``, s (>= 0).
    dt : float
        Control period, s (> 0).
    servo_period : float, optional
        Rounds ``τ`` to whole servo ticks first, as the package's simulator does
        (``round(τ / servo_period)`` ticks); ``dt`` must then be a whole number of
        ticks. None: ``τ`` as given.

    Returns
    -------
    DelaySplit
        ``q``, ``s`` and the delay modelled.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    if not (math.isfinite(delay_s) and delay_s >= 0.0):
        raise ValueError(f"delay_s must be finite and >= 0, got {delay_s!r}")
    if servo_period is not None:
        ticks_per_period = round(dt / servo_period)
        if ticks_per_period < 1 or abs(ticks_per_period * servo_period - dt) > 1e-9 * dt:
            raise ValueError(
                f"dt ({dt:g} s) must be a whole number of servo periods ({servo_period:g} s)"
            )
        # The simulator's rule (np.rint: halves to even), then exact integer arithmetic.
        ticks = int(np.rint(delay_s / servo_period))
        whole, rest = divmod(ticks, ticks_per_period)
        return DelaySplit(whole, rest * servo_period, ticks * servo_period)
    whole = math.floor(delay_s / dt + 1e-12)
    offset = delay_s - whole * dt
    if offset < 1e-12 * dt:  # round-off of a whole number of periods
        offset = 0.0
    return DelaySplit(int(whole), float(offset), float(delay_s))


def hand_segment(hand: OperatorModel, length_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the hand's exact ZOH map over ``length_s``: ``z⁺ = Φ z + Γ u``.

    ``z = (d, ḋ)`` and ``u`` (N) is the held drive of ``M d̈ + B ḋ + K_h d = u``.

    Parameters
    ----------
    hand : OperatorModel
        Mass, damping, stiffness.
    length_s : float
        Length of the piece, s (>= 0).

    Returns
    -------
    tuple of numpy.ndarray
        ``Φ (2, 2)`` and ``Γ (2,)``.
    """
    M, B, K = hand.mass_kg, hand.damping_ns_per_m, hand.stiffness_n_per_m
    augmented = np.array([[0.0, 1.0, 0.0], [-K / M, -B / M, 1.0 / M], [0.0, 0.0, 0.0]])
    exact = expm(augmented * length_s)
    return exact[:2, :2], exact[:2, 2]


def _authority(authority: Authority | str) -> str:
    return Authority.parse(authority).value


@dataclass(frozen=True)
class _Layout:
    """Where each quantity sits in the closed-loop state, and the period's pieces."""

    size: int
    previous: int | None  # d_{i−1} (operator authority), else None
    forces: int  # first of F_{i−1} … F_{i−L}
    history: int  # L
    split: DelaySplit
    first: tuple[np.ndarray, np.ndarray]  # (Φ, Γ) over [0, s)
    second: tuple[np.ndarray, np.ndarray]  # (Φ, Γ) over [s, dt)


def _layout(hand: OperatorModel, dt: float, authority: str, servo_period: float | None) -> _Layout:
    if hand.reaction_delay_s > MAX_DELAY_S:
        raise ValueError(
            f"reaction_delay_s must be <= {MAX_DELAY_S:g} s for the linear model, got "
            f"{hand.reaction_delay_s!r}"
        )
    split = delay_split(hand.reaction_delay_s, dt, servo_period)
    previous = 2 if authority == "operator" else None
    forces = 3 if previous is not None else 2
    return _Layout(
        size=forces + split.history,
        previous=previous,
        forces=forces,
        history=split.history,
        split=split,
        first=hand_segment(hand, split.offset_s),
        second=hand_segment(hand, dt - split.offset_s),
    )


def _rendered(layout: _Layout, velocity_gain: float, k: float) -> np.ndarray:
    """Row ``ℓ`` with ``ΔF_i = ℓ · X_i`` (m/s² per state unit): the saturated law, linearised."""
    row = np.zeros(layout.size)
    if layout.previous is None:  # shared: ΔF_i = −Δx2d_i / k
        row[0] = -velocity_gain / k
    else:  # operator: ΔF_i = −(Δx2d_i + Δx2d_{i−1}) / (2k)
        row[0] = row[layout.previous] = -velocity_gain / (2.0 * k)
    return row


def closed_loop_matrix(
    force_scale: float,
    hand: OperatorModel,
    *,
    velocity_gain: float,
    k: float,
    dt: float,
    authority: Authority | str = "operator",
    servo_period: float | None = None,
) -> np.ndarray:
    """Return the closed-loop state matrix ``A`` of the linearised saturated push.

    The state at control instant ``i`` is ``X_i = (Δd_i, Δḋ_i[, Δd_{i−1}], ΔF_{i−1}, …,
    ΔF_{i−L})`` (``Δd_{i−1}`` with operator authority only; ``L`` = :attr:`DelaySplit.history`),
    and ``X_{i+1} = A X_i``. Over the period the hand feels ``c_F (ΔF_i + K_h G_v ΔF_{i−q−1})``
    for ``s`` seconds, then ``c_F (ΔF_i + K_h G_v ΔF_{i−q})``.

    Parameters
    ----------
    force_scale : float
        ``c_F``, N per m/s².
    hand : OperatorModel
        The hand and its reaction.
    velocity_gain : float
        ``G``, (m/s)/m.
    k : float
        The projection's gain parameter (> 0).
    dt : float
        Control period, s.
    authority : {"operator", "shared"}
        Who flies the UAV (which linearisation of the force).
    servo_period : float, optional
        Round ``τ`` to whole ticks of this period, as the simulator does.

    Returns
    -------
    numpy.ndarray
        ``A``, square.
    """
    if not (math.isfinite(k) and k > 0.0):
        raise ValueError(f"k must be finite and > 0, got {k!r}")
    layout = _layout(hand, dt, _authority(authority), servo_period)
    return _matrix(force_scale, layout, hand, velocity_gain, k)


def _matrix(
    force_scale: float, layout: _Layout, hand: OperatorModel, G: float, k: float
) -> np.ndarray:
    n, L, q = layout.size, layout.history, layout.split.whole
    (phi_a, gamma_a), (phi_b, gamma_b) = layout.first, layout.second
    reaction = hand.stiffness_n_per_m * hand.reaction_gain_m_per_n
    rendered = _rendered(layout, G, k)

    def force(lag: int) -> np.ndarray:
        """Row giving ``ΔF_{i−lag}`` from ``X_i`` (lag 0: the law's output now)."""
        if lag == 0:
            return rendered
        row = np.zeros(n)
        row[layout.forces + lag - 1] = 1.0
        return row

    hand_rows = np.zeros((2, n))
    hand_rows[:, :2] = phi_b @ phi_a
    # Drive over each piece, N: the force now plus the delayed reaction.
    drive_a = force(0) + reaction * force(q + 1) if layout.split.offset_s > 0.0 else None
    drive_b = force(0) + reaction * force(q)
    if drive_a is not None:
        hand_rows += force_scale * np.outer(phi_b @ gamma_a, drive_a)
    hand_rows += force_scale * np.outer(gamma_b, drive_b)
    A = np.zeros((n, n))
    A[:2] = hand_rows
    if layout.previous is not None:
        A[layout.previous, 0] = 1.0  # Δd_i becomes Δd_{(i+1)−1}
    if L:
        A[layout.forces] = rendered  # ΔF_i becomes ΔF_{(i+1)−1}
        for j in range(1, L):
            A[layout.forces + j, layout.forces + j - 1] = 1.0
    return A


def loop_transfer(
    z: np.ndarray,
    hand: OperatorModel,
    *,
    velocity_gain: float,
    k: float,
    dt: float,
    authority: Authority | str = "operator",
    servo_period: float | None = None,
) -> np.ndarray:
    """Return the loop's ``P(z)`` with ``1 + c_F P(z) = 0`` its characteristic equation.

    ``P(z) = G A(z) [H_b(z)(1 + K_h G_v z^{−q}) + H_a(z)(1 + K_h G_v z^{−q−1})] / k`` with
    ``A(z)`` the law's averaging (``(1 + z^{−1})/2`` operator, 1 shared), and ``H_a``,
    ``H_b`` the displacement's responses to a force held over the first and second piece of
    the period: ``H_b = e₁ᵀ(zI − Φ)^{−1}Γ_b``, ``H_a = e₁ᵀ(zI − Φ)^{−1}Φ_bΓ_a`` (where
    ``s = 0``, ``H_a = 0`` and ``H_b`` is the usual ZOH response). An independent route to
    the boundary (a Nyquist test), used to check :func:`closed_loop_matrix`.

    Parameters
    ----------
    z : numpy.ndarray
        Complex points.
    hand, velocity_gain, k, dt, authority, servo_period
        As for :func:`closed_loop_matrix`.

    Returns
    -------
    numpy.ndarray
        ``P(z)``, shaped as ``z``.
    """
    authority = _authority(authority)
    layout = _layout(hand, dt, authority, servo_period)
    (phi_a, gamma_a), (phi_b, gamma_b) = layout.first, layout.second
    phi = phi_b @ phi_a
    z = np.asarray(z, dtype=complex)
    flat = z.ravel()
    # (zI − Φ)^{−1} for the 2×2 Φ, first row: [z − φ11, φ01] / det.
    det = (flat - phi[0, 0]) * (flat - phi[1, 1]) - phi[0, 1] * phi[1, 0]

    def response(gamma: np.ndarray) -> np.ndarray:
        return ((flat - phi[1, 1]) * gamma[0] + phi[0, 1] * gamma[1]) / det

    q = layout.split.whole
    reaction = hand.stiffness_n_per_m * hand.reaction_gain_m_per_n
    total = response(gamma_b) * (1.0 + reaction * flat ** (-q))
    if layout.split.offset_s > 0.0:
        total = total + response(phi_b @ gamma_a) * (1.0 + reaction * flat ** (-q - 1))
    averaging = (1.0 + 1.0 / flat) / 2.0 if authority == "operator" else 1.0
    return np.asarray(velocity_gain * averaging * total / k).reshape(z.shape)


@dataclass(frozen=True)
class LinearBoundary:
    """Where the linearised saturated push loses stability.

    Attributes
    ----------
    number : float
        The critical small-gain number ``c_F γ_h / k`` (inf: stable for every ``c_F``
        scanned).
    force_scale : float
        The critical ``c_F`` for the ``k`` given, N per m/s².
    gamma_h : float
        The ``γ_h`` used, (m/s)/N.
    frequency_hz : float
        The frequency of the eigenvalue that leaves the unit disc, Hz (0: a real one
        at +1; ``1/(2 dt)``: at −1).
    split : DelaySplit
        The delay modelled.
    """

    number: float
    force_scale: float
    gamma_h: float
    frequency_hz: float
    split: DelaySplit


def linear_boundary(
    hand: OperatorModel,
    device: DeviceProfile,
    *,
    k: float = 1.0,
    dt: float = 0.05,
    authority: Authority | str = "operator",
    servo_ticks: bool = True,
    gamma_h: float | None = None,
    max_number: float = 20.0,
    scan_step: float = 0.01,
    rtol: float = 1e-6,
) -> LinearBoundary:
    """Return the smallest small-gain number at which ``ρ(A) ≥ 1``.

    A scan of the number from ``scan_step`` to ``max_number`` in steps of ``scan_step``
    brackets the first crossing of ``ρ = 1``; bisection then places it to ``rtol``
    (relative).

    Parameters
    ----------
    hand : OperatorModel
        The hand and its reaction.
    device : DeviceProfile
        Supplies ``G`` (``velocity_gain``) and the servo period.
    k : float
        The projection's gain parameter (the number does not depend on it).
    dt : float
        Control period, s.
    authority : {"operator", "shared"}
        Who flies the UAV.
    servo_ticks : bool
        Round ``τ`` to whole servo ticks, as the simulator does (default); False: the
        continuous-time ``τ``.
    gamma_h : float, optional
        ``γ_h`` to express the number with (default: :meth:`OperatorModel.l2_gain
        <safeteleop.loop.operator.OperatorModel.l2_gain>`).
    max_number, scan_step, rtol : float
        The scan's end and step, and the bisection's relative tolerance.

    Returns
    -------
    LinearBoundary
        The number, ``c_F``, ``γ_h``, the frequency, the delay modelled.
    """
    authority = _authority(authority)
    G = float(device.velocity_gain)
    servo = float(device.servo_period) if servo_ticks else None
    if gamma_h is None:
        gamma_h = hand.l2_gain(device)
    layout = _layout(hand, dt, authority, servo)

    def radius(number: float) -> float:
        A = _matrix(number * k / gamma_h, layout, hand, G, k)
        return float(np.abs(np.linalg.eigvals(A)).max())

    grid = np.arange(1, round(max_number / scan_step) + 1) * scan_step
    low = 0.0
    high = math.nan
    for number in grid:
        if radius(number) >= 1.0:
            high = float(number)
            break
        low = float(number)
    if math.isnan(high):
        return LinearBoundary(math.inf, math.inf, gamma_h, math.nan, layout.split)
    while high - low > rtol * high:
        middle = 0.5 * (low + high)
        if radius(middle) >= 1.0:
            high = middle
        else:
            low = middle
    eigenvalues = np.linalg.eigvals(_matrix(high * k / gamma_h, layout, hand, G, k))
    leaving = eigenvalues[np.argmax(np.abs(eigenvalues))]
    frequency = abs(float(np.angle(leaving))) / (2.0 * math.pi * dt)
    return LinearBoundary(high, high * k / gamma_h, gamma_h, frequency, layout.split)


def radius_table(
    hand: OperatorModel,
    device: DeviceProfile,
    numbers: np.ndarray,
    *,
    k: float = 1.0,
    dt: float = 0.05,
    authority: Authority | str = "operator",
    servo_ticks: bool = True,
    gamma_h: float | None = None,
) -> np.ndarray:
    """Return ``ρ(A)`` at each small-gain number of ``numbers``.

    Parameters
    ----------
    hand, device, k, dt, authority, servo_ticks, gamma_h
        As for :func:`linear_boundary`.
    numbers : numpy.ndarray
        Small-gain numbers ``c_F γ_h / k``.

    Returns
    -------
    numpy.ndarray
        The spectral radii, shaped as ``numbers``.
    """
    authority = _authority(authority)
    G = float(device.velocity_gain)
    servo = float(device.servo_period) if servo_ticks else None
    gamma_h = hand.l2_gain(device) if gamma_h is None else gamma_h
    layout = _layout(hand, dt, authority, servo)
    flat = np.asarray(numbers, dtype=float).ravel()
    radii = [
        float(np.abs(np.linalg.eigvals(_matrix(c * k / gamma_h, layout, hand, G, k))).max())
        for c in flat
    ]
    return np.asarray(radii).reshape(np.shape(numbers))


def linear_boundaries(
    mass_kg: ArrayLike,
    damping_ns_per_m: ArrayLike,
    stiffness_n_per_m: ArrayLike,
    reaction_gain_m_per_n: ArrayLike,
    reaction_delay_s: ArrayLike,
    device: DeviceProfile,
    dt: float,
    points: int = 1001,
    authority: Authority | str = Authority.OPERATOR,
) -> FloatArray:
    """Return each hand's critical small-gain number of the linearised saturated push.

    The vectorised twin of :func:`linear_boundary`, for a population: the same loop (the
    delay rounded to servo ticks and split inside the period, as the simulator flies it)
    by a discrete Nyquist test of :func:`loop_transfer` — the open loop is stable, so the
    closed loop first loses stability at the smallest ``c_F`` where ``c_F P(e^{jθ})``
    reaches −1: ``−1/Re P`` where ``Im P`` changes sign on the negative real axis,
    interpolated between ``points`` frequencies in ``(0, π]`` (1001: within about
    ``10⁻⁴`` of the eigenvalue bisection; 20 001: ``10⁻⁶``). Returned as ``c_F γ_h / k``
    (inf: it never does), which does not depend on ``k``.

    Parameters
    ----------
    mass_kg, damping_ns_per_m, stiffness_n_per_m, reaction_gain_m_per_n, reaction_delay_s
        Each hand's parameters, ``(N,)`` or scalars.
    device : DeviceProfile
        Supplies ``G`` and the servo period (``dt`` must be a whole number of them).
    dt : float
        Control period, s.
    points : int
        Frequencies of the test.
    authority : {"operator", "shared"}
        Who flies the UAV.

    Returns
    -------
    numpy.ndarray
        ``(N,)`` numbers.
    """
    mass, damping, stiffness, gain, delay = np.broadcast_arrays(
        *(
            np.atleast_1d(np.asarray(x, dtype=np.float64))
            for x in (
                mass_kg,
                damping_ns_per_m,
                stiffness_n_per_m,
                reaction_gain_m_per_n,
                reaction_delay_s,
            )
        )
    )
    servo = float(device.servo_period)
    ticks_per_period = device.ticks_per(dt)
    ticks = np.rint(delay / servo).astype(np.int64)  # as the simulator rounds
    whole, rest = np.divmod(ticks, ticks_per_period)
    offset = rest * servo

    def segments(length: FloatArray) -> tuple[FloatArray, FloatArray]:
        augmented = np.zeros((mass.shape[0], 3, 3))
        augmented[:, 0, 1] = 1.0
        augmented[:, 1, 0] = -stiffness / mass
        augmented[:, 1, 1] = -damping / mass
        augmented[:, 1, 2] = 1.0 / mass
        exact = expm_batch(augmented * length[:, None, None])
        return exact[:, :2, :2], exact[:, :2, 2]

    phi_a, gamma_a = segments(offset)
    phi_b, gamma_b = segments(dt - offset)
    phi = phi_b @ phi_a
    late = np.einsum("nij,nj->ni", phi_b, gamma_a)  # the first piece's drive, carried on
    z = np.exp(1j * np.linspace(1e-6, np.pi, points))[None, :]
    a, b, c, d = (phi[:, i, j][:, None] for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)))
    det = (z - a) * (z - d) - b * c

    def response(g: FloatArray) -> np.ndarray:  # e₁ᵀ(zI − Φ)⁻¹ g
        return ((z - d) * g[:, 0, None] + b * g[:, 1, None]) / det

    reaction = (stiffness * gain)[:, None]
    lag = whole[:, None].astype(np.float64)
    P = response(gamma_b) * (1.0 + reaction * z**-lag)
    P = P + response(late) * (1.0 + reaction * z ** -(lag + 1.0))
    if Authority.parse(authority) is Authority.OPERATOR:
        P = P * (1.0 + 1.0 / z) / 2.0
    P = device.velocity_gain * P  # times c_F / k
    before, after = P[:, :-1], P[:, 1:]
    share = before.imag / np.where(before.imag == after.imag, 1.0, before.imag - after.imag)
    real = before.real + (after.real - before.real) * share
    crossing = (np.sign(before.imag) != np.sign(after.imag)) & (real < 0.0)
    scale = np.where(crossing, -1.0 / np.where(crossing, real, -1.0), np.inf)
    peaks = np.empty(mass.shape[0])
    peak_gains(mass, damping, stiffness, gain, delay, GAIN_GRID, peaks)
    return np.asarray(scale.min(axis=1) * device.velocity_gain * peaks, dtype=np.float64)
