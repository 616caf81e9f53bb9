r"""The haptic device: stylus displacement → commanded velocity, force → newtons.

The paper (§IV) maps the stylus displacement ``d`` (m) of a 3D Systems Touch to
the commanded velocity with a gain of 0.2 (m/s)/cm and a 1 cm dead-zone. We use
the radial, continuous dead-zone

.. math::  x_{2d} = G\, d \,\max\bigl(0,\ 1 - \delta/\lVert d \rVert\bigr),

which is 1-Lipschitz in ``d`` times ``G`` (the shrinkage map), so it never adds gain.
The rendered force ``F`` (m/s², the paper's units) becomes the device force
``f = c_F F`` (N), clamped by norm to the device's peak force.

The device's limits shape that force at the servo rate (:class:`ForceOutput`, the
same law in the batch simulator): the norm clamp; a force-rate limit, so the
law's steps at the control rate reach the hand as ramps, not kicks; a ramp of the
whole output when it is enabled (start, recovery from a fault) or disabled (a
fault: "force ramped to zero"); and a continuous-force budget, the RMS force over
a thermal time constant against the continuous rating, which warns.

Displacements are expressed in the world frame's axes (the stylus axis that
moves the UAV along world y is the device's widest one); the workspace is a box
of half-extents per world axis, at whose faces the stylus stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.validation import FloatArray

#: 0.2 (m/s)/cm, the paper's displacement-to-velocity gain, in (m/s)/m.
PAPER_VELOCITY_GAIN = 20.0
#: The paper's dead-zone radius, m.
PAPER_DEAD_ZONE = 0.01


@dataclass(frozen=True)
class DeviceProfile:
    """A haptic device and its mapping to the UAV (defaults: 3D Systems Touch, paper §IV).

    Parameters
    ----------
    velocity_gain : float
        ``G`` in (m/s) per metre of stylus displacement (0.2 (m/s)/cm = 20).
    dead_zone_m : float
        Radial dead-zone ``δ`` in metres.
    force_scale : float
        ``c_F`` in newtons per m/s² of rendered force. The default 0.3 N/(m/s²)
        renders the L2 method's typical 1–3 m/s² as 0.3–0.9 N, within the
        Touch's continuous force, and saturates only the raw CBF force.
    peak_force_n : float
        Largest force the device renders (norm), N. Touch: 3.3 N.
    continuous_force_n : float
        Force the device sustains continuously, N. Touch: 0.88 N.
    workspace_half_m : tuple of float
        Half-extent of the stylus workspace along each world axis, m. Touch:
        160 × 120 × 70 mm; the wide axis drives world y (towards the wall).
    servo_rate_hz : float
        Device loop rate. Touch: 1 kHz.
    force_rate_n_per_s : float
        Largest rate of change of the force vector, N/s (``inf``: none). The default
        100 N/s renders a step of the Touch's continuous force in 9 ms, a fifth of
        the paper's control period.
    force_ramp_s : float
        Time for the whole output to ramp from off to on (and back), s, > 0.
    thermal_time_constant_s : float
        Window of the continuous-force budget (RMS of the force), s, > 0.
    """

    velocity_gain: float = PAPER_VELOCITY_GAIN
    dead_zone_m: float = PAPER_DEAD_ZONE
    force_scale: float = 0.3
    peak_force_n: float = 3.3
    continuous_force_n: float = 0.88
    workspace_half_m: tuple[float, ...] = field(default=(0.06, 0.08, 0.035))
    servo_rate_hz: float = 1000.0
    force_rate_n_per_s: float = 100.0
    force_ramp_s: float = 0.2
    thermal_time_constant_s: float = 30.0

    def __post_init__(self) -> None:
        validation.positive("velocity_gain", self.velocity_gain)
        validation.nonnegative("dead_zone_m", self.dead_zone_m)
        validation.positive("force_scale", self.force_scale)
        validation.positive("peak_force_n", self.peak_force_n)
        validation.positive("continuous_force_n", self.continuous_force_n)
        validation.positive("servo_rate_hz", self.servo_rate_hz)
        if not self.force_rate_n_per_s > 0.0:
            raise ValueError(f"force_rate_n_per_s must be > 0 (inf: no limit), "
                             f"got {self.force_rate_n_per_s!r}")
        validation.positive("force_ramp_s", self.force_ramp_s)
        validation.positive("thermal_time_constant_s", self.thermal_time_constant_s)
        extents = tuple(float(x) for x in self.workspace_half_m)
        if not extents or any(not np.isfinite(x) or x <= self.dead_zone_m for x in extents):
            raise ValueError(
                "workspace_half_m must be finite half-extents larger than dead_zone_m, "
                f"got {self.workspace_half_m!r}"
            )
        object.__setattr__(self, "workspace_half_m", extents)

    @property
    def servo_period(self) -> float:
        """Device loop period, s."""
        return 1.0 / self.servo_rate_hz

    def workspace(self, m: int) -> FloatArray:
        """Return the workspace half-extents for the first ``m`` world axes, m.

        Parameters
        ----------
        m : int
            Position dimension.

        Returns
        -------
        numpy.ndarray
            ``(m,)`` half-extents.
        """
        if m > len(self.workspace_half_m):
            raise ValueError(f"workspace_half_m has {len(self.workspace_half_m)} axes, need {m}")
        return np.array(self.workspace_half_m[:m])

    def max_speed(self, m: int) -> FloatArray:
        """Largest commanded speed along each axis (stylus at the workspace face), m/s.

        Parameters
        ----------
        m : int
            Position dimension.

        Returns
        -------
        numpy.ndarray
            ``(m,)`` speeds.
        """
        return self.velocity_gain * (self.workspace(m) - self.dead_zone_m)

    def commanded_velocity(self, d_m: ArrayLike) -> FloatArray:
        """Return ``x2d`` (m/s) for stylus displacement ``d_m`` (m), dead-zone applied.

        Parameters
        ----------
        d_m : array_like
            Stylus displacement ``(..., m)`` in metres.

        Returns
        -------
        numpy.ndarray
            Commanded velocity, m/s.
        """
        d = np.asarray(d_m, dtype=np.float64)
        norm = np.sqrt(np.sum(d * d, axis=-1, keepdims=True))
        shrink = np.maximum(0.0, 1.0 - self.dead_zone_m / np.maximum(norm, 1e-300))
        return self.velocity_gain * d * shrink

    def displacement_for(self, x2d: ArrayLike) -> FloatArray:
        """Return the stylus displacement (m) that commands ``x2d`` (inverse map).

        Parameters
        ----------
        x2d : array_like
            Commanded velocity ``(..., m)``, m/s.

        Returns
        -------
        numpy.ndarray
            Displacement in metres (zero for a zero command).
        """
        command = np.asarray(x2d, dtype=np.float64)
        speed = np.sqrt(np.sum(command * command, axis=-1, keepdims=True))
        direction = command / np.maximum(speed, 1e-300)
        radius = np.where(speed > 0.0, speed / self.velocity_gain + self.dead_zone_m, 0.0)
        return direction * radius

    def device_force(self, F: ArrayLike) -> FloatArray:
        """Return the device force ``c_F F`` (N), clamped by norm to the peak force.

        Parameters
        ----------
        F : array_like
            Rendered force ``(..., m)`` in m/s².

        Returns
        -------
        numpy.ndarray
            Force in newtons.
        """
        return self.clamped(self.force_scale * np.asarray(F, dtype=np.float64))

    def clamped(self, force_n: ArrayLike) -> FloatArray:
        """Return ``force_n`` (N) clamped by norm to the peak force.

        Parameters
        ----------
        force_n : array_like
            Force ``(..., m)``, N.

        Returns
        -------
        numpy.ndarray
            The clamped force, N.
        """
        force = np.asarray(force_n, dtype=np.float64)
        norm = np.sqrt(np.sum(force * force, axis=-1, keepdims=True))
        return force * np.minimum(1.0, self.peak_force_n / np.maximum(norm, 1e-300))


@dataclass(frozen=True)
class ForceSegment:
    """The device force over one control period, as the servo loop renders it.

    At servo tick ``j = 0, 1, …`` of the period the force is
    ``g_j (R0 + ΔR α_j)`` with ``α_j = min(1, (j+1) c)`` (the rate limit moves the
    force in a straight line towards the held target, at most ``rate·period`` per
    tick) and ``g_j = clip(g0 + s (j+1), 0, 1)`` (the output ramp). Batch-first:
    arrays ``(..., m)`` and ``(...,)``.
    """

    start: FloatArray
    delta: FloatArray
    rate: FloatArray
    gain: FloatArray
    slope: FloatArray

    def end(self, ticks: int) -> tuple[FloatArray, FloatArray]:
        """Return the rate-limited force (before the ramp) and the gain after ``ticks`` ticks.

        Parameters
        ----------
        ticks : int
            Ticks in the period.

        Returns
        -------
        tuple of numpy.ndarray
            ``(R, g)``.
        """
        alpha = np.minimum(1.0, ticks * self.rate)
        return (self.start + self.delta * alpha[..., None],
                ramp_gain(self.gain + self.slope * ticks))


def ramp_gain(value: ArrayLike) -> FloatArray:
    """Clip a ramp gain to [0, 1], snapping round-off within 1e-12 of either end.

    Parameters
    ----------
    value : array_like
        The unclipped gain.

    Returns
    -------
    numpy.ndarray
        The gain: exactly 0 when ramped off, exactly 1 when on.
    """
    g = np.clip(np.asarray(value, dtype=float), 0.0, 1.0)
    return np.where(g < 1e-12, 0.0, np.where(g > 1.0 - 1e-12, 1.0, g))


def force_segment(device: DeviceProfile, limited: FloatArray, gain: FloatArray,
                  target_n: FloatArray, enabled: ArrayLike, period: float) -> ForceSegment:
    """Return the next period's :class:`ForceSegment`.

    Parameters
    ----------
    device : DeviceProfile
        Rate limit and ramp time.
    limited : numpy.ndarray
        Rate-limited force at the end of the last period ``(..., m)``, N.
    gain : numpy.ndarray
        Output gain at the end of the last period ``(...,)``.
    target_n : numpy.ndarray
        The held device force ``(..., m)``, N (already clamped to the peak).
    enabled : array_like
        Whether the output is on ``(...,)`` (off: ramp down).
    period : float
        Tick length, s.

    Returns
    -------
    ForceSegment
        The period's force.
    """
    delta = target_n - limited
    distance = np.sqrt(np.sum(delta * delta, axis=-1))
    step = device.force_rate_n_per_s * period
    with np.errstate(divide="ignore"):
        rate = np.where(distance > 0.0, step / distance, math.inf)
    ramp = period / device.force_ramp_s
    slope = np.where(np.asarray(enabled, dtype=bool), ramp, -ramp)
    return ForceSegment(start=np.asarray(limited, dtype=float), delta=delta,
                        rate=np.asarray(rate, dtype=float),
                        gain=np.asarray(gain, dtype=float), slope=slope)


class ForceOutput:
    """The device's force output at its servo rate (see the module docstring).

    Call :meth:`hold` at each control instant with the law's device force, then
    :meth:`tick` at each servo tick for the force to render.

    Parameters
    ----------
    device : DeviceProfile
        The limits.
    dim : int
        Force dimension.
    period : float, optional
        Tick length, s (default the servo period).
    """

    def __init__(self, device: DeviceProfile, dim: int, period: float | None = None) -> None:
        self.device = device
        self.dim = dim
        self.period = device.servo_period if period is None else validation.positive(
            "period", period)
        self._decay = self.period / device.thermal_time_constant_s
        self.reset()

    def reset(self) -> None:
        """Output off, nothing held, budget cold."""
        self._limited = np.zeros(self.dim)
        self._gain = np.zeros(())
        self.target_n = np.zeros(self.dim)
        self._segment = force_segment(self.device, self._limited, self._gain, self.target_n,
                                      False, self.period)
        self._scalars = (float(self._segment.rate), float(self._segment.gain),
                         float(self._segment.slope))
        self._tick = 0
        self.force_n = np.zeros(self.dim)
        self.mean_square_n2 = 0.0
        self.over_budget = False

    def hold(self, target_n: ArrayLike | None, enabled: bool) -> None:
        """Start a control period: render ``target_n`` (N) if ``enabled``, else ramp off.

        Parameters
        ----------
        target_n : array_like or None
            The law's device force, N (clamped here to the peak). None, or a
            non-finite or malformed target, keeps the previous one: a disabled output
            ramps the last good force down.
        enabled : bool
            Whether the output is on.
        """
        if self._tick:
            self._limited, self._gain = self._segment.end(self._tick)
        target = np.asarray(np.nan if target_n is None else target_n, dtype=float)
        if target.shape == (self.dim,) and np.all(np.isfinite(target)):
            self.target_n = self.device.clamped(target)
        self._segment = force_segment(self.device, self._limited, self._gain, self.target_n,
                                      enabled, self.period)
        self._scalars = (float(self._segment.rate), float(self._segment.gain),
                         float(self._segment.slope))
        self._tick = 0

    def tick(self) -> FloatArray:
        """Return the force for the next servo tick, N; update the continuous budget."""
        # ForceSegment.at in scalar arithmetic: this runs at 1 kHz in the live loop.
        rate, gain, slope = self._scalars
        self._tick += 1
        alpha = min(1.0, self._tick * rate)
        g = min(1.0, max(0.0, gain + slope * self._tick))
        g = 0.0 if g < 1e-12 else 1.0 if g > 1.0 - 1e-12 else g  # as ramp_gain
        self.force_n = g * (self._segment.start + self._segment.delta * alpha)
        square = float(self.force_n @ self.force_n)
        self.mean_square_n2 += (square - self.mean_square_n2) * self._decay
        limit = self.device.continuous_force_n ** 2
        # 10 % hysteresis so the warning does not chatter at the rating.
        self.over_budget = (self.mean_square_n2 > limit if not self.over_budget
                            else self.mean_square_n2 > 0.81 * limit)
        return self.force_n

    @property
    def gain(self) -> float:
        """Output gain now, in [0, 1]."""
        _, gain, slope = self._scalars
        return float(ramp_gain(gain + slope * self._tick))
