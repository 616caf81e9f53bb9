"""Haptic generators: the stateful objects a control loop calls once per period.

One generator per method of the paper, sharing the :class:`HapticGenerator` protocol so
that the simulation loop, the batch simulator and the live loop use any of them alike:

- :class:`RawCBFGenerator`: ``F = F_ref`` (no projection, no guarantee);
- :class:`PassivityGenerator`: the passivity projection (paper §III-C);
- :class:`L2GainGenerator`: the finite-L2-gain projection with its tank (§III-D).

Configuration is checked once, in the constructor; :meth:`step` runs the compiled kernel
(:mod:`safeteleop.law.kernels.compiled`) or, with ``backend="numpy"``, the pure-NumPy
kernels, and gives the same numbers either way. A sample whose input is not finite (or
lies at a round obstacle's centre) gets zero force, keeps its tank energy, is counted in
:attr:`fault_count` and logged.
"""

from __future__ import annotations

import abc
import logging
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from safeteleop.law import limits
from safeteleop.law.authority import (
    Authority,
    check_shared_gains,
    limit_command,
    reached_velocity,
)
from safeteleop.law.cbf.barriers import (
    CENTRE_TOLERANCE,
    SAMPLED_KIND,
    Barrier,
    BarrierKind,
    PackedBarriers,
    as_barriers,
    barriers_dim,
    pack,
)
from safeteleop.law.cbf.filter import DEFAULT_K, solve_qp_daqp
from safeteleop.law.cbf.reference_force import reference_force_unchecked
from safeteleop.law.kernels import compiled
from safeteleop.law.kernels.compiled import step_one
from safeteleop.law.kernels.one_sample import vectors_of
from safeteleop.law.laws import L2Law, Law, PassivityLaw, RawLaw
from safeteleop.law.projection.l2_gain import l2_projection_unchecked
from safeteleop.law.projection.passivity import passivity_projection_unchecked
from safeteleop.law.projection.storage import EnergyRate
from safeteleop.law.protocol import Backend, LawGenerator, fixed_parameter
from safeteleop.validation import FloatArray, finite_rows

logger = logging.getLogger(__name__)


STATUS_REASONS = {
    compiled.STATUS_NONFINITE: "non-finite p, v, x2d or tank energy",
    compiled.STATUS_CENTRE: "position at the centre of a round obstacle (inside it)",
    compiled.STATUS_OUT_OF_RANGE: (
        f"an input beyond {compiled.MAX_INPUT:g} in magnitude, or a step that overflowed"
    ),
}


def _guard_overflow(
    F: FloatArray, F_ref: FloatArray, E_next: FloatArray, E: FloatArray, status: np.ndarray
) -> None:
    """Put samples whose step overflowed in the safe state (zero force, tank kept)."""
    bad = (status == compiled.STATUS_OK) & ~(finite_rows(F, F_ref) & np.isfinite(E_next))
    if bad.any():
        status[bad] = compiled.STATUS_OUT_OF_RANGE
        F[bad] = 0.0
        F_ref[bad] = 0.0
        E_next[bad] = E[bad]


class CBFGenerator(LawGenerator, abc.ABC):
    """The shared machinery: CBF reference force, a projection, optional tank.

    Parameters
    ----------
    barriers : Barrier or sequence of Barrier
        The obstacles.
    dt : float
        Control period, s, > 0.
    law : Law, optional
        The force law and its parameters (:mod:`safeteleop.law.laws`); default: the law
        of ``parameters``.
    K : pair of float
        CBF gains ``(k0, k1)``, both > 0.
    backend : {"numba", "numpy"}
        The compiled kernel or pure NumPy, with the same results.
    command_limit : float
        The fastest velocity command sent, m/s (> 0; default
        :data:`~safeteleop.law.limits.COMMAND_LIMIT`, the default device's largest):
        :attr:`command` is bounded to it (:func:`~safeteleop.law.authority.limit_command`).
    **parameters : Any
        The law's parameters (those its law has), when no ``law`` is given. With
        ``authority="shared"`` the UAV flies the filtered command (:attr:`command`; ``K``
        and ``dt`` within :func:`~safeteleop.law.authority.check_shared_gains`).
    """

    _method_code: ClassVar[int]
    law: Law = fixed_parameter("law", "The force law and its parameters.")
    barriers: tuple[Barrier, ...] = fixed_parameter("barriers", "The obstacles.")
    dim: int | None = fixed_parameter("dim", "The position dimension the barriers fix (None: any).")
    dt: float = fixed_parameter("dt", "Control period, s.")
    K: tuple[float, float] = fixed_parameter("K", "CBF gains ``(k0, k1)``.")
    k: float = fixed_parameter("k", "The projection's gain parameter.")
    k_v: float = fixed_parameter("k_v", "Storage scale.")
    E_max: float = fixed_parameter("E_max", "Tank capacity.")
    E0: float = fixed_parameter("E0", "Initial tank energy.")
    energy_rate: EnergyRate = fixed_parameter("energy_rate", "The storage rate balanced.")
    backend: Backend = fixed_parameter("backend", "Compiled kernel or pure NumPy.")
    authority: Authority = fixed_parameter("authority", "Who flies the UAV.")
    command_limit: float = fixed_parameter("command_limit", "The fastest velocity command, m/s.")

    def __init__(
        self,
        barriers: Barrier | Sequence[Barrier],
        dt: float,
        law: Law | None = None,
        *,
        K: Sequence[float] = DEFAULT_K,
        backend: Backend | str = Backend.NUMBA,
        command_limit: float | None = None,
        **parameters: Any,
    ) -> None:
        law = self._law_of(law, parameters)
        self._command_limit = limits.command_limit(command_limit)
        self._barriers = as_barriers(barriers)
        self._dim = barriers_dim(self.barriers)
        if self.dim is not None and self.dim < 2:
            raise ValueError(
                f"barriers must be in m >= 2 dimensions (the UAV moves at least in "
                f"a plane), got m = {self.dim}"
            )
        self._dt = limits.period(dt)
        self._K = limits.cbf_gains(K)
        if law.authority is Authority.SHARED:  # the safety theorem's gains and period
            check_shared_gains(self._K, self._dt)
        self._law = law
        self._k = law.k
        self._k_v = law.storage_scale(self.dt)
        self._E_max = law.E_max
        self._E0 = law.E0
        self._energy_rate = law.energy_rate
        self._backend = Backend.parse(backend)
        self._authority = law.authority
        self._rate_code = (
            compiled.RATE_PAPER if self.energy_rate is EnergyRate.PAPER else compiled.RATE_SAMPLED
        ) + (compiled.RATE_SHARED if self.authority is Authority.SHARED else 0)
        if law.projection is not None:
            limits.check_ratio(law.projection, self.energy_rate, self.k, self.k_v, self.dt)
        self.fault_count = 0
        self._faulted = False
        self._paused: np.ndarray | None = None
        self.reset()

    def reset(self) -> None:
        """Return to the initial state: tank at ``E0``, no last step, batch shape unbound."""
        self._shape: tuple[int, ...] | None = None
        self._packed: PackedBarriers | None = None
        self._energy = np.array([self.E0])
        self._F_ref = np.zeros(0)
        self._x2d: FloatArray = np.zeros(0)
        self._status = np.zeros(0, dtype=np.int8)
        self._one_sample = False
        self._one_constants: tuple[PackedBarriers, FloatArray, FloatArray] | None = None

    @property
    def energy(self) -> FloatArray:
        """Tank energy after the last step, batch shape ``(...)``."""
        shape = self._shape[:-1] if self._shape is not None else ()
        return self._energy.reshape(shape).copy()

    @property
    def reference_force(self) -> FloatArray:
        """``F_ref`` of the last step, ``(..., m)`` in m/s² (empty before the first step)."""
        if self._shape is None:
            return np.zeros(0)
        return self._F_ref.reshape(self._shape).copy()

    @property
    def command(self) -> FloatArray:
        """The velocity command the UAV flies after the last step, ``(..., m)`` in m/s.

        The person's ``x2d`` (operator authority), or ``x2d + dt·F_ref`` (shared
        autonomy: the UAV then flies ``u_cbf``), bounded to :attr:`command_limit`
        (:func:`~safeteleop.law.authority.limit_command`; zero where the step's input
        was not finite); empty before the first step.
        """
        if self._shape is None:
            return np.zeros(0)
        x2d = np.array(self._x2d).reshape(self._shape)
        F_ref = self.reference_force
        return limit_command(
            reached_velocity(x2d, F_ref, self.dt, self.authority), F_ref, self.command_limit
        )

    @property
    def status(self) -> np.ndarray:
        """Per-sample status of the last step (``compiled.STATUS_*``; empty before a step)."""
        if self._shape is None:
            return np.zeros(0, dtype=np.int8)
        return self._status.reshape(self._shape[:-1]).copy()

    def _bind(self, shape: tuple[int, ...]) -> None:
        if len(shape) == 0 or (self.dim is not None and shape[-1] != self.dim) or shape[-1] < 2:
            expected = f"(..., {self.dim})" if self.dim is not None else "(..., m) with m >= 2"
            raise ValueError(f"p must have shape {expected}, got {shape}")
        count = int(np.prod(shape[:-1], dtype=np.int64))
        if self._shape is None:
            self._energy = np.full(count, self.E0)
        elif self._shape != shape:
            raise ValueError(
                f"p has shape {shape} but this generator runs a batch of shape {self._shape};"
                " call reset() to change it"
            )
        self._shape = shape
        self._packed = pack(self.barriers, shape[-1], sampled=self.authority is Authority.SHARED)

    def step(
        self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike, paused: ArrayLike | None = None
    ) -> FloatArray:
        """Advance one control period and return the rendered force ``F``.

        Parameters
        ----------
        p : array_like
            UAV position ``(m,)`` or a batch ``(..., m)``, metres.
        v : array_like
            UAV velocity, same shape, m/s.
        x2d : array_like
            Commanded velocity, same shape, m/s.
        paused : array_like, optional
            Boolean, batch shape: loops in the safe state, whose force and reference
            force are zero and whose tank keeps its energy (status ``STATUS_PAUSED``,
            not a fault).

        Returns
        -------
        numpy.ndarray
            ``F`` in m/s², same shape; zero for samples with faulty input.

        """
        if self._one_sample and paused is None and vectors_of(self._shape, p, v, x2d):  # type: ignore[arg-type]
            # One sample, as in the last step: the compiled one-sample path.
            F = step_one(p, v, x2d, *self._one_args)
            if F is not None:  # OK; anything else takes the general path
                self._x2d = x2d  # type: ignore[assignment]  # a float64 vector (checked)
                return F
        position = np.asarray(p, dtype=np.float64)
        velocity = np.asarray(v, dtype=np.float64)
        command = np.asarray(x2d, dtype=np.float64)
        if position.shape != self._shape:
            self._bind(position.shape)
        if velocity.shape != position.shape or command.shape != position.shape:
            raise ValueError(
                f"p, v and x2d must have one shape, got {position.shape}, "
                f"{velocity.shape}, {command.shape}"
            )
        m = position.shape[-1]
        P = position.reshape(-1, m)
        V = velocity.reshape(-1, m)
        X2D = command.reshape(-1, m)
        self._paused = None
        if paused is not None:
            mask = np.broadcast_to(np.asarray(paused, dtype=bool), position.shape[:-1]).reshape(-1)
            if mask.any():  # a non-finite sample gets zero force and keeps its tank
                self._paused = mask
                P = np.where(mask[:, None], np.nan, P)
        if self.backend is Backend.NUMBA:
            F = self._step_compiled(P, V, X2D)
        else:
            F = self._step_numpy(P, V, X2D)
        self._x2d = X2D
        return F.reshape(position.shape)

    def _step_compiled(self, P: FloatArray, V: FloatArray, X2D: FloatArray) -> FloatArray:
        packed = self._packed
        assert packed is not None
        F = np.empty_like(P)
        F_ref = np.empty_like(P)
        E_next = np.empty_like(self._energy)
        status = np.empty(P.shape[0], dtype=np.int8)
        kernel = (
            compiled.haptic_step_parallel
            if P.shape[0] >= compiled.PARALLEL_FROM
            else compiled.haptic_step
        )
        # The compiled kernels take many arguments: a few to a line, not one.
        # fmt: off
        not_ok = kernel(P, V, X2D, self._energy, packed.kinds, packed.vectors, packed.scalars,
                        self.K[0], self.K[1], self._method_code, self.k, self.k_v, self.dt,
                        self.E_max, self._rate_code, F, F_ref, E_next, status)
        # fmt: on
        if not_ok:
            for n in np.flatnonzero(status == compiled.STATUS_NEEDS_QP):
                status[n] = self._finish_by_qp(int(n), P, V, X2D, F, F_ref, E_next)
        self._finish(F_ref, E_next, status, closed_form=not not_ok)
        return F

    def _finish_by_qp(
        self,
        n: int,
        P: FloatArray,
        V: FloatArray,
        X2D: FloatArray,
        F: FloatArray,
        F_ref: FloatArray,
        E_next: FloatArray,
    ) -> int:
        """Solve sample ``n``'s CBF-QP with DAQP, then project it (rows the kernel left).

        Returns its status: OK, or out of range if its projection overflowed.
        """
        packed = self._packed
        assert packed is not None
        row = slice(n, n + 1)
        nb, m = packed.vectors.shape
        A = np.empty((1, nb, m))
        b = np.empty((1, nb))
        compiled.constraint_rows_batch(
            P[row], V[row], packed.kinds, packed.vectors, packed.scalars, self.K[0], self.K[1], A, b
        )
        u_ref = (X2D[n] - V[n]) / self.dt
        F_ref[n] = solve_qp_daqp(u_ref, A[0], b[0]) - u_ref
        # fmt: off
        overflowed = compiled.project_batch(F_ref[row], X2D[row], V[row], self._energy[row],
                                            self._method_code, self.k, self.k_v, self.dt,
                                            self.E_max, self._rate_code, F[row], E_next[row])
        # fmt: on
        return compiled.STATUS_OUT_OF_RANGE if overflowed else compiled.STATUS_OK

    def _step_numpy(self, P: FloatArray, V: FloatArray, X2D: FloatArray) -> FloatArray:
        packed = self._packed
        assert packed is not None
        status = np.zeros(P.shape[0], dtype=np.int8)
        # |x| <= MAX_INPUT is false for NaN and infinities too (as in the compiled kernel).
        limit = compiled.MAX_INPUT
        with np.errstate(invalid="ignore"):
            finite = (
                (np.abs(P) <= limit).all(axis=1)
                & (np.abs(V) <= limit).all(axis=1)
                & (np.abs(X2D) <= limit).all(axis=1)
                & (np.abs(self._energy) <= limit)
            )
        if not finite.all():
            real = (
                np.isfinite(P).all(axis=1)
                & np.isfinite(V).all(axis=1)
                & np.isfinite(X2D).all(axis=1)
                & np.isfinite(self._energy)
            )
            status[~finite] = np.where(
                real[~finite], compiled.STATUS_OUT_OF_RANGE, compiled.STATUS_NONFINITE
            )
        shapes = packed.kinds % SAMPLED_KIND
        round_shapes = shapes != int(BarrierKind.HALF_SPACE)
        if np.any(round_shapes):
            delta = P[:, None, :] - packed.vectors[None, round_shapes, :]
            planar = np.where(shapes[round_shapes] == int(BarrierKind.SPHERE), P.shape[1], 2)
            mask = np.arange(P.shape[1])[None, :] < planar[:, None]
            distance = np.sqrt(np.sum(np.where(mask[None], delta, 0.0) ** 2, axis=-1))
            centre = finite & np.any(distance <= CENTRE_TOLERANCE, axis=1)
            status[centre] = compiled.STATUS_CENTRE
        good = status == 0
        F = np.zeros_like(P)
        F_ref = np.zeros_like(P)
        E_next = np.where(np.isfinite(self._energy), self._energy, 0.0)
        if np.any(good):
            shared = self.authority is Authority.SHARED  # the sampled-data rows (§4)
            F_ref[good] = reference_force_unchecked(
                P[good], V[good], X2D[good], self.barriers, self.dt, *self.K, sampled=shared
            )
            F[good], E_next[good] = self._project_numpy(
                F_ref[good], X2D[good], V[good], self._energy[good]
            )
        _guard_overflow(F, F_ref, E_next, self._energy, status)
        self._finish(F_ref, E_next, status)
        return F

    @abc.abstractmethod
    def _project_numpy(
        self, F_ref: FloatArray, x2d: FloatArray, v: FloatArray, E: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Return ``(F, E_next)`` for checked rows (the method's NumPy projection)."""

    def _one_sample_args(
        self,
        F_ref: FloatArray,
        E_next: FloatArray,
        status: np.ndarray,
    ) -> FloatArray:
        """Set the one-sample kernel's arguments; return the tank, a view it updates."""
        packed = self._packed
        assert packed is not None
        constants = self._one_constants
        if constants is None or constants[0] is not packed:  # built once per binding
            state = np.array(
                [
                    0.0,
                    self.K[0],
                    self.K[1],
                    self._method_code,
                    self.k,
                    self.k_v,
                    self.dt,
                    self.E_max,
                    self._rate_code,
                ]
            )
            rows = np.column_stack([packed.kinds, packed.vectors, packed.scalars]).astype(
                np.float64
            )
            constants = self._one_constants = (packed, state, rows)
        state = constants[1]
        state[0] = E_next[0]  # the tank first, then the constants
        self._one_args = (F_ref, status, state, constants[2])
        return state[:1]

    def _finish(
        self, F_ref: FloatArray, E_next: FloatArray, status: np.ndarray, closed_form: bool = False
    ) -> None:
        # After a compiled step of one sample that needed no QP and is not paused nor a
        # fault, the next steps of one sample take the one-sample path (which hands a
        # step that needs the QP back to the general path).
        one = (
            closed_form
            and self.backend is Backend.NUMBA
            and F_ref.shape[0] == 1
            and self._shape is not None
            and len(self._shape) == 1
            and self._paused is None
            and not status[0]
        )
        if one:
            E_next = self._one_sample_args(F_ref, E_next, status)
        self._one_sample = one
        self._F_ref = F_ref
        self._energy = E_next
        faults = int(np.count_nonzero(status))
        if self._paused is not None:  # paused rows are not faults
            status[self._paused] = compiled.STATUS_PAUSED
            faults -= int(np.count_nonzero(self._paused))
        self._status = status
        if faults:
            self.fault_count += faults
            if not self._faulted:
                codes = sorted(
                    set(status[(status != 0) & (status != compiled.STATUS_PAUSED)].tolist())
                )
                reasons = "; ".join(STATUS_REASONS[code] for code in codes)
                logger.warning(
                    "%s: zero force for %d sample(s): %s", type(self).__name__, faults, reasons
                )
        self._faulted = faults > 0

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(barriers={len(self.barriers)}, dt={self.dt:g}, "
            f"K={self.K}, k={self.k:g}, k_v={self.k_v:g}, E_max={self.E_max:g}, "
            f"energy_rate={self.energy_rate.value!r}, backend={self.backend.value!r}, "
            f"authority={self.authority.value!r})"
        )


class RawCBFGenerator(CBFGenerator, law=RawLaw):
    """``F = F_ref``: the CBF reference force rendered as is (no stability guarantee).

    Parameters
    ----------
    barriers, dt, law, K, backend
        As for every :class:`CBFGenerator`.
    **parameters : Any
        Of :class:`~safeteleop.law.laws.RawLaw` (``authority``).
    """

    _method_code = compiled.METHOD_RAW

    def _project_numpy(
        self, F_ref: FloatArray, x2d: FloatArray, v: FloatArray, E: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        return F_ref.copy(), E.copy()


class PassivityGenerator(CBFGenerator, law=PassivityLaw):
    """The passivity projection of ``F_ref`` (paper §III-C), the baseline.

    Parameters
    ----------
    barriers, dt, law, K, backend
        As for every :class:`CBFGenerator`.
    **parameters : Any
        Of :class:`~safeteleop.law.laws.PassivityLaw`: ``k``, ``k_v``, ``energy_rate``,
        ``authority``; ``k*k_v/dt`` within :func:`~safeteleop.law.limits.ratio_limit`.
    """

    _method_code = compiled.METHOD_PASSIVITY

    def _project_numpy(
        self, F_ref: FloatArray, x2d: FloatArray, v: FloatArray, E: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        return passivity_projection_unchecked(
            F_ref, x2d, v, self.k, self.k_v, self.dt, self.energy_rate, self.authority
        ), E.copy()


class L2GainGenerator(CBFGenerator, law=L2Law):
    """The finite-L2-gain projection with an energy tank (paper §III-D, corrected).

    ``L2GainGenerator(barriers, dt, k=…, E_max=…)`` and
    ``L2Law(k=…, E_max=…).create(barriers, dt)`` build the same generator.

    Parameters
    ----------
    barriers, dt, law, K, backend
        As for every :class:`CBFGenerator`.
    **parameters : Any
        Of :class:`~safeteleop.law.laws.L2Law`: ``k`` (the L2 gain from ``x2d`` to ``F``
        is at most ``1/k``), ``k_v``, ``E_max`` (0 disables the tank), ``E0``,
        ``energy_rate`` (:mod:`safeteleop.law.projection.storage`) and ``authority``
        (:mod:`safeteleop.law.authority`; with shared autonomy the tank carries a debt
        where the ball is empty, docs/theory/shared_autonomy.md).
    """

    _method_code = compiled.METHOD_L2

    def _project_numpy(
        self, F_ref: FloatArray, x2d: FloatArray, v: FloatArray, E: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        return l2_projection_unchecked(
            F_ref,
            x2d,
            v,
            E,
            self.k,
            self.k_v,
            self.dt,
            self.E_max,
            self.energy_rate,
            self.authority,
        )
