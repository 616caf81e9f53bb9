r"""The haptic device: stylus displacement → commanded velocity, force → newtons.

The paper (§IV) maps the stylus displacement ``d`` (m) of a 3D Systems Touch to
the commanded velocity with a gain of 0.2 (m/s)/cm and a 1 cm dead-zone. We use
the radial, continuous dead-zone

.. math::  x_{2d} = G\, d \,\max\bigl(0,\ 1 - \delta/\lVert d \rVert\bigr),

which is 1-Lipschitz in ``d`` times ``G`` (the shrinkage map), so it never adds gain.
The rendered force ``F`` (m/s², the paper's units) becomes the device force
``f = c_F F`` (N), clamped by norm to the device's peak force.

Displacements are expressed in the world frame's axes (the stylus axis that
moves the UAV along world y is the device's widest one); the workspace is a box
of half-extents per world axis, at whose faces the stylus stops.
"""

from __future__ import annotations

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
    """

    velocity_gain: float = PAPER_VELOCITY_GAIN
    dead_zone_m: float = PAPER_DEAD_ZONE
    force_scale: float = 0.3
    peak_force_n: float = 3.3
    continuous_force_n: float = 0.88
    workspace_half_m: tuple[float, ...] = field(default=(0.06, 0.08, 0.035))
    servo_rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        validation.positive("velocity_gain", self.velocity_gain)
        validation.nonnegative("dead_zone_m", self.dead_zone_m)
        validation.positive("force_scale", self.force_scale)
        validation.positive("peak_force_n", self.peak_force_n)
        validation.positive("continuous_force_n", self.continuous_force_n)
        validation.positive("servo_rate_hz", self.servo_rate_hz)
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
        force = self.force_scale * np.asarray(F, dtype=np.float64)
        norm = np.sqrt(np.sum(force * force, axis=-1, keepdims=True))
        return force * np.minimum(1.0, self.peak_force_n / np.maximum(norm, 1e-300))
