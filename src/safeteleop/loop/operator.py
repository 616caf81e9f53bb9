r"""The simulated operator: a passive hand plus a voluntary, delayed reaction (SPEC §3).

A person both yields to a force and reacts to it. The stylus position ``d`` (m)
is a mass-spring-damper pulled towards the intended displacement and pushed by
the device force ``f`` (N):

.. math::  M \ddot d + B \dot d + K_h (d - d_{int}(t)) = f ,

(defaults ``M = 0.554 kg``, ``B = 6.45 N·s/m``, ``K_h = 135 N/m``: van Beek et al.,
Sci. Rep. 2015, srep18004), and the intention is a plan plus the felt force,
scaled and delayed by a reaction time:

.. math::  d_{int}(t) = d_{plan}(t) + G_v\, f(t - \tau).

With ``G_v = 0`` the operator ignores the cue. The hand is integrated exactly
(zero-order hold on the force) at the device rate.

The operator's L2 gain from device force to commanded velocity is

.. math::

    \gamma_h = G \sup_\omega
    \frac{\lvert K_h G_v e^{-j\omega\tau} + 1 \rvert}{\lvert K_h - M\omega^2 + jB\omega \rvert},

where ``G`` is the device's velocity gain (the dead-zone and the workspace stops
are nonexpansive, so they do not add gain). The small-gain condition of the
paper is ``c_F γ_h / k < 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import interpolate, linalg

from safeteleop import validation
from safeteleop.loop.device import DeviceProfile
from safeteleop.validation import FloatArray


@dataclass(frozen=True)
class OperatorModel:
    """Parameters of the simulated operator.

    Parameters
    ----------
    mass_kg : float
        Hand-stylus mass ``M``, kg.
    damping_ns_per_m : float
        Hand damping ``B``, N·s/m.
    stiffness_n_per_m : float
        Hand (arm) stiffness ``K_h``, N/m.
    reaction_gain_m_per_n : float
        ``G_v``: how far (m) the intention moves per newton felt. The default
        0.05 m/N makes a felt 0.5 N take 2.5 cm off the intended displacement
        (0.5 m/s of command at the paper's gain): the operator heeds the cue,
        while ``c_F γ_h / k`` stays below 1 for every condition of the paper.
    reaction_delay_s : float
        ``τ``, the voluntary reaction time, s.
    """

    mass_kg: float = 0.554
    damping_ns_per_m: float = 6.45
    stiffness_n_per_m: float = 135.0
    reaction_gain_m_per_n: float = 0.05
    reaction_delay_s: float = 0.2

    def __post_init__(self) -> None:
        validation.positive("mass_kg", self.mass_kg)
        validation.positive("damping_ns_per_m", self.damping_ns_per_m)
        validation.positive("stiffness_n_per_m", self.stiffness_n_per_m)
        validation.nonnegative("reaction_gain_m_per_n", self.reaction_gain_m_per_n)
        validation.nonnegative("reaction_delay_s", self.reaction_delay_s)

    def frequency_response(self, omega: ArrayLike) -> FloatArray:
        """Return ``|d/f|(jω)`` in m/N, from device force to stylus displacement.

        Parameters
        ----------
        omega : array_like
            Angular frequencies, rad/s.

        Returns
        -------
        numpy.ndarray
            Magnitudes.
        """
        w = np.asarray(omega, dtype=np.float64)
        M, B, K = self.mass_kg, self.damping_ns_per_m, self.stiffness_n_per_m
        numerator = K * self.reaction_gain_m_per_n * np.exp(-1j * w * self.reaction_delay_s) + 1
        return np.abs(numerator / (K - M * w**2 + 1j * B * w))

    def l2_gain(self, device: DeviceProfile) -> float:
        """Return ``γ_h``, the L2 gain from device force (N) to commanded velocity (m/s).

        Parameters
        ----------
        device : DeviceProfile
            Supplies the velocity gain ``G``.

        Returns
        -------
        float
            ``γ_h`` in (m/s)/N.
        """
        omega_n = np.sqrt(self.stiffness_n_per_m / self.mass_kg)
        grid = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 40001)])
        dense = np.linspace(0.2 * omega_n, 3.0 * omega_n, 40001)  # around the resonance
        peak = max(float(np.max(self.frequency_response(grid))),
                   float(np.max(self.frequency_response(dense))))
        return device.velocity_gain * peak


@dataclass(frozen=True)
class IntentionPlan:
    """The operator's plan ``d_plan(t)``: keyframes joined by a shape-preserving cubic.

    Parameters
    ----------
    times : array_like
        Strictly increasing keyframe times, s.
    displacement_m : array_like
        ``(n, m)`` intended stylus displacement at each keyframe, m.
    interpolation : {"pchip", "smoothstep"}
        ``pchip``: shape-preserving cubic (C¹); ``smoothstep``: each segment eased with
        ``3u² − 2u³`` (C¹, zero velocity at every keyframe), the form the batch
        simulator evaluates in its compiled kernel.
    """

    times: FloatArray
    displacement_m: FloatArray
    interpolation: str

    def __init__(self, times: ArrayLike, displacement_m: ArrayLike,
                 interpolation: str = "pchip") -> None:
        t = validation.vectors("times", times)
        d = validation.vectors("displacement_m", displacement_m)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"times must be a list of at least 2 times, got shape {t.shape}")
        if np.any(np.diff(t) <= 0):
            raise ValueError("times must be strictly increasing")
        if d.ndim != 2 or d.shape[0] != t.size:
            raise ValueError(
                f"displacement_m must have one row per time ({t.size}), got shape {d.shape}"
            )
        if interpolation not in ("pchip", "smoothstep"):
            raise ValueError(
                f"interpolation must be 'pchip' or 'smoothstep', got {interpolation!r}")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "displacement_m", d)
        object.__setattr__(self, "interpolation", interpolation)
        # PCHIP: C¹, no overshoot between keyframes (a person does not wobble past a hold).
        object.__setattr__(self, "_curve", interpolate.PchipInterpolator(t, d, axis=0))

    @classmethod
    def from_velocity(cls, times: ArrayLike, velocity: ArrayLike,
                      device: DeviceProfile) -> IntentionPlan:
        """Build the plan from intended commanded velocities (m/s), via the device map.

        Parameters
        ----------
        times : array_like
            Keyframe times, s.
        velocity : array_like
            ``(n, m)`` intended commanded velocity at each keyframe, m/s.
        device : DeviceProfile
            Maps velocity back to displacement (inverse gain and dead-zone).

        Returns
        -------
        IntentionPlan
            The plan.
        """
        return cls(times, device.displacement_for(validation.vectors("velocity", velocity)))

    @property
    def dim(self) -> int:
        """Displacement dimension m."""
        return int(self.displacement_m.shape[1])

    def __call__(self, t: ArrayLike) -> FloatArray:
        """Return ``d_plan(t)`` (held constant outside the keyframes).

        Parameters
        ----------
        t : array_like
            Time(s), s.

        Returns
        -------
        numpy.ndarray
            Displacement ``(..., m)``, m.
        """
        clipped = np.clip(t, self.times[0], self.times[-1])
        if self.interpolation == "smoothstep":
            return smoothstep_plan(clipped, self.times, self.displacement_m)
        return np.asarray(self._curve(clipped))  # type: ignore[attr-defined]


def smoothstep_plan(t: ArrayLike, times: FloatArray, keyframes: FloatArray) -> FloatArray:
    """Evaluate keyframes ``(n, m)`` at ``t`` with smoothstep-eased segments.

    Parameters
    ----------
    t : array_like
        Times inside ``[times[0], times[-1]]``, s.
    times : numpy.ndarray
        Keyframe times ``(n,)``.
    keyframes : numpy.ndarray
        ``(n, m)`` displacements.

    Returns
    -------
    numpy.ndarray
        ``(..., m)`` displacements.
    """
    t = np.asarray(t, dtype=np.float64)
    index = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
    u = (t - times[index]) / (times[index + 1] - times[index])
    ease = u * u * (3.0 - 2.0 * u)
    start = keyframes[index]
    return start + (keyframes[index + 1] - start) * ease[..., None]


class SimulatedOperator:
    """The operator as a device-rate dynamical system: force in, stylus displacement out.

    Parameters
    ----------
    model : OperatorModel
        Hand and reaction parameters.
    plan : IntentionPlan
        The intention ``d_plan(t)``.
    device : DeviceProfile
        The device (servo period, workspace).
    """

    def __init__(self, model: OperatorModel, plan: IntentionPlan,
                 device: DeviceProfile) -> None:
        self.model = model
        self.plan = plan
        self.device = device
        self.dim = plan.dim
        self.period = device.servo_period
        self._limit = device.workspace(self.dim)
        M, B, K = model.mass_kg, model.damping_ns_per_m, model.stiffness_n_per_m
        # Exact zero-order-hold discretisation of z = (d, ḋ), input K·d_int + f.
        augmented = np.zeros((3, 3))
        augmented[:2, :2] = [[0.0, 1.0], [-K / M, -B / M]]
        augmented[1, 2] = 1.0 / M
        transition = linalg.expm(augmented * self.period)
        self._phi = transition[:2, :2]
        self._gamma = transition[:2, 2]
        self._delay_ticks = round(model.reaction_delay_s / self.period)
        # The plan sampled once at the device rate (held after its last keyframe).
        ticks = np.arange(int(np.ceil(plan.times[-1] / self.period)) + 2) * self.period
        self._plan_ticks = plan(ticks)
        self.reset()

    def reset(self) -> None:
        """Start at rest on the plan's first displacement, with no felt force."""
        self.t = 0.0
        self._tick = 0
        self.d = self._plan_ticks[0].copy()
        self.d_dot = np.zeros(self.dim)
        self._felt = np.zeros((self._delay_ticks + 1, self.dim))
        self._head = 0

    def step(self, force_n: FloatArray) -> FloatArray:
        """Feel ``force_n`` (N) for one servo period and return the new displacement (m).

        Parameters
        ----------
        force_n : numpy.ndarray
            ``(m,)`` device force during this period, N.

        Returns
        -------
        numpy.ndarray
            Stylus displacement after the period, m.
        """
        self._felt[self._head] = force_n
        delayed = self._felt[(self._head + 1) % self._felt.shape[0]]
        self._head = (self._head + 1) % self._felt.shape[0]
        plan = self._plan_ticks[min(self._tick, self._plan_ticks.shape[0] - 1)]
        intention = plan + self.model.reaction_gain_m_per_n * delayed
        drive = self.model.stiffness_n_per_m * intention + force_n
        d = self._phi[0, 0] * self.d + self._phi[0, 1] * self.d_dot + self._gamma[0] * drive
        d_dot = self._phi[1, 0] * self.d + self._phi[1, 1] * self.d_dot + self._gamma[1] * drive
        # The workspace faces stop the stylus (an inelastic end stop).
        stopped = np.abs(d) > self._limit
        self.d = np.clip(d, -self._limit, self._limit)
        self.d_dot = np.where(stopped, 0.0, d_dot)
        self._tick += 1
        self.t = self._tick * self.period
        return self.d
