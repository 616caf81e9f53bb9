r"""The haptic device: stylus displacement → commanded velocity, force → newtons.

The paper (§IV) maps the stylus displacement ``d`` (m) of a 3D Systems Touch to
the commanded velocity with a gain of 0.2 (m/s)/cm and a 1 cm dead-zone. We use
the radial, continuous dead-zone

.. math::  x_{2d} = G\, d \,\max\bigl(0,\ 1 - \delta/\lVert d \rVert\bigr),

which is 1-Lipschitz in ``d`` times ``G`` (the shrinkage map), so it never adds gain.
The rendered force ``F`` (m/s², the paper's units) becomes the device force
``f = c_F F`` (N), clamped by norm to the device's peak force.

The device's limits shape that force at the servo rate (:class:`ForceOutput`): the
norm clamp; a force-rate limit, so the law's steps at the control rate reach the hand
as ramps, not kicks; a ramp of the whole output when it is enabled (start, recovery
from a fault) or disabled (a fault: "force ramped to zero"); and a continuous-force
budget, the RMS force over a thermal time constant against the continuous rating,
which warns.

Each rule is one compiled function, batch-first over rows ``(N, m)``, that the object
path (:class:`DeviceProfile`, :class:`ForceOutput`) and the batch simulator's kernels
call alike: :func:`commanded_velocities` (gain and dead-zone), :func:`device_forces`
(scale and peak clamp), and the output stage's segments — :func:`begin_segments`,
:func:`end_segments`, and :func:`segment_value` for the force at a tick.

Displacements are expressed in the world frame's axes (the stylus axis that
moves the UAV along world y is the device's widest one); the workspace is a box
of half-extents per world axis, at whose faces the stylus stops. The map clips the
displacement to that box first, so no input commands more than the device reaches
(``‖x2d‖ ≤ G (‖w‖ − δ)``, :meth:`DeviceProfile.max_command_speed`); :class:`InputGuard`
also refuses glitches and flags what it clipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.validation import FloatArray

#: 0.2 (m/s)/cm, the paper's displacement-to-velocity gain, in (m/s)/m.
PAPER_VELOCITY_GAIN = 20.0
#: The paper's dead-zone radius, m.
PAPER_DEAD_ZONE = 0.01


#: Below this a norm counts as zero in the factors (never a division by zero).
_TINY = 1e-300
#: A ramp gain within this of 0 or 1 is snapped to it (round-off of the ramp's slope).
_SNAP = 1e-12


@njit(cache=True, error_model="numpy", inline="always")
def dead_zone_factor(norm, dead_zone):  # pragma: no cover - compiled
    """``max(0, 1 − δ/‖d‖)``: the radial dead-zone's shrink factor of a displacement."""
    return max(0.0, 1.0 - dead_zone / max(norm, _TINY))


@njit(cache=True, error_model="numpy", inline="always")
def clamp_factor(norm, peak):  # pragma: no cover - compiled
    """``min(1, f_peak/‖f‖)``: the factor that clamps a force of norm ``norm`` to ``peak``."""
    return min(1.0, peak / max(norm, _TINY))


@njit(cache=True, error_model="numpy", inline="always")
def ramp_gain(value):  # pragma: no cover - compiled
    """Clip the output gain ``value`` to [0, 1], snapping round-off to exactly 0 or 1."""
    g = min(1.0, max(0.0, value))
    return 0.0 if g < _SNAP else (1.0 if g > 1.0 - _SNAP else g)


@njit(cache=True, error_model="numpy", inline="always")
def limit_and_ramp(clock, rate, gain, slope):  # pragma: no cover - compiled
    """``(α, g)`` of a segment after ``clock`` ticks: rate-limit progress and output gain."""
    return min(1.0, clock * rate), ramp_gain(gain + slope * clock)


@njit(cache=True, error_model="numpy", inline="always")
def segment_value(start, delta, clock, rate, gain, slope):  # pragma: no cover - compiled
    """One axis of a segment's force at tick ``clock`` (1, 2, …): ``g (start + Δ α)``, N."""
    alpha, g = limit_and_ramp(clock, rate, gain, slope)
    return g * (start + delta * alpha)


@njit(cache=True, error_model="numpy", inline="always")
def _row_norm(X, n, scale):  # pragma: no cover - compiled
    """``‖scale · X[n]‖`` (a scale of 1 changes nothing: ``x · 1.0`` is ``x``)."""
    norm_sq = 0.0
    for a in range(X.shape[1]):
        value = X[n, a] * scale
        norm_sq += value * value
    return math.sqrt(norm_sq)


@njit(cache=True, error_model="numpy", inline="always")
def within(x, limit):  # pragma: no cover - compiled
    """``x`` clipped to ``[−limit, limit]``; NaN and ±inf give NaN (for the watchdog to see).

    An infinite displacement is not a full deflection: clipped, ``Infinity`` from a page
    once flew full stick with no fault. It stays non-finite, and the watchdog names it.
    """
    if math.isinf(x):
        return math.nan
    return limit if x > limit else (-limit if x < -limit else x)


@njit(cache=True, error_model="numpy")
def reached(D, limit, out):  # pragma: no cover - compiled
    """Every row of ``D (N, m)`` clipped to the workspace ``±limit`` (:func:`within`)."""
    for n in range(D.shape[0]):
        for a in range(D.shape[1]):
            out[n, a] = within(D[n, a], limit[a])


@njit(cache=True, error_model="numpy")
def commanded_velocities(D, gain, dead_zone, limit, out):  # pragma: no cover - compiled
    """``x2d = G d max(0, 1 − δ/‖d‖)`` for every row of ``D (N, m)``, into ``out``.

    ``d`` is first clipped to the workspace ``±limit`` (per axis), so no displacement
    commands more than the device reaches, whatever an input path delivers.
    """
    m = D.shape[1]
    reached = np.empty(m)
    for n in range(D.shape[0]):
        norm_sq = 0.0
        for a in range(m):
            reached[a] = within(D[n, a], limit[a])
            norm_sq += reached[a] * reached[a]
        shrink = dead_zone_factor(math.sqrt(norm_sq), dead_zone)
        for a in range(m):
            out[n, a] = gain * reached[a] * shrink


@njit(cache=True, error_model="numpy")
def device_forces(F, scale, peak, out):  # pragma: no cover - compiled
    """``f = c_F F`` clamped by norm to ``peak`` for every row (``scale (N,)``: ``c_F``), N."""
    for n in range(F.shape[0]):
        clamp = clamp_factor(_row_norm(F, n, scale[n]), peak)
        for a in range(F.shape[1]):
            out[n, a] = F[n, a] * scale[n] * clamp


@njit(cache=True, error_model="numpy")
def begin_segments(
    candidate,
    update,
    enabled,
    peak,
    limited,
    gain,
    target,
    step,
    ramp,
    start,
    delta,
    rate,
    gain0,
    slope,
):  # pragma: no cover - compiled
    """Start every row's segment of the next control period (in place).

    Where ``update``, the held ``target`` becomes ``candidate`` clamped by norm to
    ``peak`` (elsewhere the last target is kept: a disabled output ramps it down). The
    rate limit moves the force in a straight line from ``limited`` towards ``target``,
    at most ``step`` newtons per tick (``rate``: the fraction of the way per tick); the
    output gain ramps from ``gain`` by ``ramp`` per tick, up where ``enabled``, else down.
    """
    N, m = limited.shape
    for n in range(N):
        if update[n]:
            clamp = clamp_factor(_row_norm(candidate, n, 1.0), peak)
            for a in range(m):
                target[n, a] = candidate[n, a] * clamp
        distance_sq = 0.0
        for a in range(m):
            start[n, a] = limited[n, a]
            delta[n, a] = target[n, a] - limited[n, a]
            distance_sq += delta[n, a] * delta[n, a]
        distance = math.sqrt(distance_sq)
        rate[n] = step / distance if distance > 0.0 else math.inf
        gain0[n] = gain[n]
        slope[n] = ramp if enabled[n] else -ramp


@njit(cache=True, error_model="numpy")
def end_segments(
    start, delta, rate, gain0, slope, ticks, limited, gain
):  # pragma: no cover - compiled
    """Move every row's rate-limited force and output gain to tick ``ticks`` of its segment."""
    N, m = start.shape
    for n in range(N):
        alpha, g = limit_and_ramp(float(ticks), rate[n], gain0[n], slope[n])
        for a in range(m):
            limited[n, a] = start[n, a] + delta[n, a] * alpha
        gain[n] = g


@njit(cache=True, error_model="numpy")
def segment_forces(start, delta, rate, gain0, slope, clock, out):  # pragma: no cover
    """Every row's force at tick ``clock`` of its segment (:func:`segment_value`), N."""
    N, m = start.shape
    for n in range(N):
        for a in range(m):
            out[n, a] = segment_value(
                start[n, a], delta[n, a], float(clock), rate[n], gain0[n], slope[n]
            )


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
    max_stylus_speed_m_per_s : float
        The fastest a hand moves the stylus, m/s, > 0: a sample further from the last
        than this allows is a glitch (:class:`InputGuard`). The default 10 m/s is far
        above a person's reach (≈ 2 m/s) and far below a driver's glitch at 1 kHz.
    thermal_time_constant_s : float
        Window of the continuous-force budget (RMS of the force), s, > 0.
    """

    velocity_gain: float = validation.bounded(PAPER_VELOCITY_GAIN, strict=True, maximum=1e4)
    dead_zone_m: float = validation.bounded(PAPER_DEAD_ZONE, maximum=1.0)
    force_scale: float = validation.bounded(0.3, strict=True, maximum=1e3)
    peak_force_n: float = validation.bounded(3.3, strict=True, maximum=1e4)
    continuous_force_n: float = validation.bounded(0.88, strict=True, maximum=1e4)
    workspace_half_m: tuple[float, ...] = field(default=(0.06, 0.08, 0.035))
    servo_rate_hz: float = validation.bounded(1000.0, strict=True, maximum=10_000.0)
    force_rate_n_per_s: float = 100.0
    force_ramp_s: float = validation.bounded(0.2, strict=True, maximum=60.0)
    thermal_time_constant_s: float = validation.bounded(30.0, strict=True, maximum=3600.0)
    max_stylus_speed_m_per_s: float = validation.bounded(10.0, strict=True, maximum=1e3)

    def __post_init__(self) -> None:
        validation.check_fields(self)
        if not self.force_rate_n_per_s > 0.0:
            raise ValueError(
                f"force_rate_n_per_s must be > 0 (inf: no limit), got {self.force_rate_n_per_s!r}"
            )
        extents = tuple(float(x) for x in self.workspace_half_m)
        if not extents or any(
            not np.isfinite(x) or x <= self.dead_zone_m or x > 10.0 for x in extents
        ):
            raise ValueError(
                "workspace_half_m must be half-extents larger than dead_zone_m and <= 10 m, "
                f"got {self.workspace_half_m!r}"
            )
        object.__setattr__(self, "workspace_half_m", extents)

    @property
    def servo_period(self) -> float:
        """Device loop period, s."""
        return 1.0 / self.servo_rate_hz

    def ticks_per(self, dt: float) -> int:
        """Return the servo ticks in a control period ``dt`` (s), a whole number of them.

        Parameters
        ----------
        dt : float
            Control period, s.

        Returns
        -------
        int
            ``dt`` over the servo period.
        """
        servo = self.servo_period
        ticks = round(validation.positive("dt", dt) / servo)
        if ticks < 1 or abs(ticks * servo - dt) > 1e-9 * dt:
            raise ValueError(f"dt ({dt:g} s) must be a whole number of servo periods ({servo:g} s)")
        return ticks

    def workspace(self, m: int) -> FloatArray:
        """Return the workspace half-extents ``(m,)`` for the first ``m`` world axes, m."""
        if m > len(self.workspace_half_m):
            raise ValueError(f"workspace_half_m has {len(self.workspace_half_m)} axes, need {m}")
        return np.array(self.workspace_half_m[:m])

    def max_speed(self, m: int) -> FloatArray:
        """Return the largest command ``(m,)`` along each of ``m`` axes (stylus at a face), m/s."""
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
        rows = np.ascontiguousarray(d.reshape(-1, d.shape[-1]))
        out = np.empty_like(rows)
        commanded_velocities(
            rows, self.velocity_gain, self.dead_zone_m, self.workspace(rows.shape[1]), out
        )
        return out.reshape(d.shape)

    def max_command_speed(self, m: int) -> float:
        """Return the largest ``‖x2d‖`` the device commands in ``m`` axes: ``G (‖w‖ − δ)``, m/s.

        The stylus is clipped to the workspace box of half-extents ``w`` before the map,
        so this bound holds for any displacement (:meth:`commanded_velocity`); it is the
        ``command_limit`` a loop gives its generator, so that no command — the person's,
        or the filter's under shared autonomy — is faster than the device can ask for.
        """
        return self.velocity_gain * max(
            float(np.linalg.norm(self.workspace(m))) - self.dead_zone_m, 0.0
        )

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
        # Scaled by the largest entry first: the squares of a 1e-157 m/s command would be
        # subnormal, and its direction off by far more than round-off.
        largest = np.max(np.abs(command), axis=-1, keepdims=True)
        unit = command / np.where(largest > 0.0, largest, 1.0)
        length = np.sqrt(np.sum(unit * unit, axis=-1, keepdims=True))
        direction = unit / np.where(length > 0.0, length, 1.0)
        speed = largest * length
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
        force = np.asarray(F, dtype=np.float64)
        rows = np.ascontiguousarray(force.reshape(-1, force.shape[-1]))
        out = np.empty_like(rows)
        device_forces(rows, np.full(rows.shape[0], self.force_scale), self.peak_force_n, out)
        return out.reshape(force.shape)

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
        rows = np.ascontiguousarray(force.reshape(-1, force.shape[-1]))
        out = np.empty_like(rows)
        device_forces(rows, np.ones(rows.shape[0]), self.peak_force_n, out)
        return out.reshape(force.shape)


class InputGuard:
    """The device's check of every displacement an input path delivers (page, ROS, operator).

    A sample outside the workspace is clipped to it; a sample further from the last one
    accepted than the stylus can move in the time between them
    (``max_stylus_speed_m_per_s``) is a glitch and is refused (the last one is kept).
    Either is flagged, for the station to raise ``input_out_of_range``. A non-finite or
    malformed sample passes through unchanged: the watchdogs turn it into the safe state.

    Parameters
    ----------
    device : DeviceProfile
        Workspace and stylus speed.
    dim : int
        Displacement dimension.
    """

    def __init__(self, device: DeviceProfile, dim: int) -> None:
        self.device = device
        self.dim = dim
        self.limit = device.workspace(dim)
        self.reset()

    def reset(self) -> None:
        """Forget the last sample."""
        self._last: FloatArray | None = None
        self._arrival = -math.inf
        self._flagged = False

    def check(self, arrival: float, d_m: ArrayLike) -> tuple[FloatArray, bool]:
        """Return the displacement to fly (m) and whether the sample was out of range.

        Parameters
        ----------
        arrival : float
            When the sample arrived, s (the same sample may be checked again: it keeps
            its verdict).
        d_m : array_like
            The displacement delivered, m.

        Returns
        -------
        tuple
            The displacement and the flag.
        """
        d = np.asarray(d_m, dtype=float)
        if d.shape != (self.dim,) or not np.all(np.isfinite(d)):
            return d, False
        if arrival == self._arrival and self._last is not None:
            return self._last.copy(), self._flagged  # the same sample as last time
        clipped = np.empty((1, self.dim))
        reached(d.reshape(1, self.dim), self.limit, clipped)  # the map's own clip
        clipped = clipped[0]
        flagged = bool(np.any(clipped != d))
        if self._last is not None and arrival > self._arrival:
            reach = self.device.max_stylus_speed_m_per_s * (arrival - self._arrival)
            if float(np.linalg.norm(clipped - self._last)) > reach:
                self._arrival, self._flagged = arrival, True
                return self._last.copy(), True
        self._last, self._arrival, self._flagged = clipped, arrival, flagged
        return clipped.copy(), flagged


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
        self.period = (
            device.servo_period if period is None else validation.positive("period", period)
        )
        self._decay = self.period / device.thermal_time_constant_s
        self.reset()

    def reset(self) -> None:
        """Output off, nothing held, budget cold."""
        dim = self.dim
        self._limited = np.zeros((1, dim))
        self._gain = np.zeros(1)
        self._target = np.zeros((1, dim))
        # The segment of this control period (device.begin_segments), one row.
        self._start = np.zeros((1, dim))
        self._delta = np.zeros((1, dim))
        self._rate = np.full(1, math.inf)
        self._gain0 = np.zeros(1)
        self._slope = np.full(1, -self.period / self.device.force_ramp_s)
        self._force = np.zeros((1, dim))
        self._tick = 0
        self.force_n = np.zeros(dim)
        self.mean_square_n2 = 0.0
        self.over_budget = False

    @property
    def target_n(self) -> FloatArray:
        """The held device force the output moves towards, N."""
        return self._target[0].copy()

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
            end_segments(
                self._start,
                self._delta,
                self._rate,
                self._gain0,
                self._slope,
                self._tick,
                self._limited,
                self._gain,
            )
        candidate = np.asarray(np.nan if target_n is None else target_n, dtype=float)
        update = candidate.shape == (self.dim,) and bool(np.all(np.isfinite(candidate)))
        device = self.device
        begin_segments(
            candidate.reshape(1, self.dim) if update else self._target,
            np.array([update]),
            np.array([enabled]),
            device.peak_force_n,
            self._limited,
            self._gain,
            self._target,
            device.force_rate_n_per_s * self.period,
            self.period / device.force_ramp_s,
            self._start,
            self._delta,
            self._rate,
            self._gain0,
            self._slope,
        )
        self._tick = 0

    def tick(self) -> FloatArray:
        """Return the force for the next servo tick, N; update the continuous budget."""
        self._tick += 1
        segment_forces(
            self._start, self._delta, self._rate, self._gain0, self._slope, self._tick, self._force
        )
        self.force_n = self._force[0].copy()
        square = float(self.force_n @ self.force_n)
        self.mean_square_n2 += (square - self.mean_square_n2) * self._decay
        limit = self.device.continuous_force_n**2
        # 10 % hysteresis so the warning does not chatter at the rating.
        self.over_budget = (
            self.mean_square_n2 > limit
            if not self.over_budget
            else self.mean_square_n2 > 0.81 * limit
        )
        return self.force_n

    @property
    def gain(self) -> float:
        """Output gain now, in [0, 1]."""
        _, gain = limit_and_ramp(float(self._tick), self._rate[0], self._gain0[0], self._slope[0])
        return float(gain)
