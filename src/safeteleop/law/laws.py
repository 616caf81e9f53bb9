"""The force laws and their parameters: every default of every law, in this one file.

A law is a frozen dataclass of its parameters — :class:`RawLaw`, :class:`PassivityLaw`,
:class:`L2Law` (the paper's three) and the related-work baselines — and names its
:class:`Method`. It is the one place that declares a parameter, its default and its
admissible range: the generators take a law (and forward their keywords to it), the
command line builds its flags from these signatures, scenario and sweep files are parsed
into these objects, and the documentation lists them from here. Everything that lists
or parses laws reads :data:`LAWS`; nothing else dispatches on the method.

The feasibility limits that tie a law's parameters to the control period (the storage
ratio ``k·k_v/dt``) are in :mod:`safeteleop.law.limits`, checked where ``dt`` is known
(:meth:`Law.create`). :meth:`Law.create` builds the law's generator, the class registered
for it in :mod:`safeteleop.law.registry`.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from safeteleop import validation
from safeteleop.law import limits
from safeteleop.law.authority import Authority
from safeteleop.law.cbf.filter import DEFAULT_K
from safeteleop.law.projection.l2_gain import l2_radius_sq, l2_supply
from safeteleop.law.projection.passivity import passivity_ball
from safeteleop.law.projection.storage import EnergyRate, default_storage_scale
from safeteleop.law.protocol import Backend, HapticGenerator, Method
from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    from safeteleop.law.cbf.barriers import Barrier


def parameter(
    default: Any,
    minimum: float | None = 0.0,
    strict: bool = False,
    optional: bool = False,
    doc: str = "",
) -> Any:
    """Return the dataclass field of a law parameter: its default, range and meaning.

    Parameters
    ----------
    default : Any
        The default.
    minimum : float, optional
        Smallest admissible value (None: any finite number).
    strict : bool
        Whether ``minimum`` itself is excluded.
    optional : bool
        Whether None is admissible (meaning the law's default rule).
    doc : str
        What it is, with its unit (the command line's help and the documentation).

    Returns
    -------
    dataclasses.Field
        The field (:func:`safeteleop.validation.bounded`, ``doc`` in its metadata).
    """
    spec = validation.bounded(default, minimum, strict, optional, maximum=limits.LARGEST).metadata
    return dataclasses.field(default=default, metadata={**spec, "doc": doc})


def choice(default: enum.Enum, doc: str) -> Any:
    """Return the dataclass field of a parameter that names a choice (an enumeration)."""
    return dataclasses.field(default=default, metadata={"choices": type(default), "doc": doc})


@dataclass(frozen=True)
class _Flown:
    """Who flies the UAV, a field of every law (keyword-only, after its own parameters)."""

    authority: Authority = field(
        default=Authority.OPERATOR,
        kw_only=True,
        metadata={
            "choices": Authority,
            "doc": "who flies the UAV: the person's command (the paper) "
            "or the CBF-filtered one (haptic shared autonomy)",
        },
    )


class Law(_Flown):
    """Base of every law's parameter dataclass (see the module docstring).

    The parameters of the L2 bound ``∫‖F‖²dt ≤ (1/k²)∫‖x2d‖²dt + (2/k)(V(0) + E0)``
    are attributes of every law: a law without a gain parameter or a tank is measured
    against ``k = 1``, ``E0 = 0`` and the paper's storage scale, and guarantees nothing
    (:attr:`guaranteed` False; under shared autonomy only the L2 law keeps it).

    Every law has an ``authority`` (:class:`~safeteleop.law.authority.Authority`): the
    paper's ``"operator"`` (the UAV flies the person's command) or ``"shared"`` (haptic
    shared autonomy: it flies the CBF-filtered command, the projections balance the
    storage along that loop; docs/theory/shared_autonomy.md). Labels of shared laws end
    in `` shared``.

    Parameters
    ----------
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method: ClassVar[Method]
    #: The generator class that runs the law (registered by it, :mod:`.registry`).
    generator: ClassVar[Any] = None
    #: Whether the force is a projection with a gain parameter ``k`` (the small-gain
    #: number ``c_F γ_h / k`` is about it); :attr:`guaranteed` says whether it keeps the
    #: inequality by construction under its authority.
    projected: ClassVar[bool] = False
    #: Whether the generator is built on the CBF reference force (takes ``backend``).
    cbf: ClassVar[bool] = True
    #: The projection whose storage ratio ``k·k_v/dt`` is limited (:mod:`.limits`).
    projection: ClassVar[str | None] = None
    #: The name that starts the label, when not the method's (``"raw CBF"``).
    title: ClassVar[str | None] = None
    #: The paper's values (§IV): the defaults of the laws that have these parameters too.
    k: float = 1.0
    k_v: float | None = None
    E_max: float = 0.0
    E0: float = 0.0
    energy_rate: EnergyRate = EnergyRate.PAPER

    def __post_init__(self) -> None:
        if "energy_rate" in self.__dataclass_fields__:
            object.__setattr__(self, "energy_rate", EnergyRate.parse(self.energy_rate))
        object.__setattr__(self, "authority", Authority.parse(self.authority))
        validation.check_fields(self)

    @property
    def guaranteed(self) -> bool:
        """Whether the paper's L2 inequality holds by construction (up to a reported debt).

        Every projected law with the person in authority; with shared autonomy only the
        L2 law, whose tank carries the debt of an empty ball (the passivity projections
        render the ball's centre there, unaccounted).
        """
        return self.projected and (self.authority is Authority.OPERATOR or self.method is Method.L2)

    @property
    def label(self) -> str:
        """Name in tables, figures and file names: the method and its non-default values."""
        changed = [
            f" {spec.name}={getattr(self, spec.name):g}"
            for spec in dataclasses.fields(self)
            if spec.name != "authority" and getattr(self, spec.name) != spec.default
        ]
        return (self.title or self.method.value) + "".join(changed) + self._shared_suffix

    @property
    def _shared_suffix(self) -> str:
        return " shared" if self.authority is Authority.SHARED else ""

    def storage_scale(self, dt: float) -> float:
        """Return ``k_v`` for control period ``dt`` (s): the law's, or the paper's ``dt/(2k)``."""
        return default_storage_scale(dt, self.k) if self.k_v is None else self.k_v

    def allowed_force(
        self, x2d: FloatArray, v: FloatArray, energy: FloatArray, dt: float
    ) -> FloatArray:
        """Return the largest ``‖F‖`` (m/s²) the law allows at each step: ``inf`` without a bound.

        Parameters
        ----------
        x2d, v : numpy.ndarray
            Command and velocity ``(..., m)`` at each step, m/s.
        energy : numpy.ndarray
            The tank before each step ``(...)``.
        dt : float
            Control period, s.

        Returns
        -------
        numpy.ndarray
            ``(...)`` norms.
        """
        return np.full(np.shape(x2d)[:-1], np.inf)

    def create(
        self,
        barriers: Barrier | Sequence[Barrier],
        dt: float,
        K: Sequence[float] = DEFAULT_K,
        backend: Backend | str = "numba",
        command_limit: float | None = None,
    ) -> HapticGenerator:
        """Return a fresh generator of this law.

        Parameters
        ----------
        barriers : Barrier or sequence of Barrier
            The obstacles.
        dt : float
            Control period, s.
        K : pair of float
            CBF gains (the reference force; with shared autonomy the UAV flies its filter).
        backend : {"numba", "numpy"}
            Kernel implementation (laws on the CBF force only).
        command_limit : float, optional
            The fastest command sent, m/s (default ``limits.COMMAND_LIMIT``).

        Returns
        -------
        HapticGenerator
            The generator.
        """
        if self.generator is None:
            raise LookupError(
                f"no generator for {type(self).__name__}: import safeteleop.law.registry"
            )
        options: dict[str, Any] = {"K": K, "command_limit": command_limit}
        if self.cbf:
            options.update(backend=backend)
        return self.generator(barriers, dt, self, **options)

    def as_dict(self) -> dict[str, Any]:
        """Return the method and the parameters as plain data (the bound's first)."""
        own = {
            spec.name: getattr(self, spec.name)
            for spec in dataclasses.fields(self)
            if spec.name not in ("k", "E_max", "E0", "energy_rate", "k_v", "authority")
        }
        return {
            "method": self.method.value,
            "authority": self.authority.value,
            "k": self.k,
            "E_max": self.E_max,
            "E0": self.E0,
            "energy_rate": self.energy_rate.value,
            **own,
        }


#: What the projections' parameters are (the command line's help and the documentation).
_K_DOC = "the projection's gain: the L2 gain from x2d to F is at most 1/k, (m/s²)/(m/s)"
_K_V_DOC = "storage scale k_v of V = (k_v/2)‖v‖², s"
_E_MAX_DOC = "energy tank capacity (0 disables the tank), (m/s)² s"
_E0_DOC = "initial tank energy, at most E_max, (m/s)² s"
_RATE_DOC = "the storage rate balanced: the paper's continuous V̇ or the sampled loop's exact ΔV/dt"
_MAX_FORCE_DOC = "largest force, m/s²"


@dataclass(frozen=True)
class RawLaw(Law):
    """``F = F_ref``: the CBF reference force rendered as is (no guarantee).

    Parameters
    ----------
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.RAW
    title = "raw CBF"


@dataclass(frozen=True)
class _ProjectedLaw(Law):
    """A projection of the CBF force, with the paper's guarantee: its gain and storage scale."""

    projected = True
    #: The parameters its label always shows, after the method's name.
    shown: ClassVar[tuple[str, ...]] = ("k",)
    k: float = parameter(Law.k, minimum=limits.SMALLEST_GAIN, doc=_K_DOC)
    k_v: float | None = parameter(Law.k_v, strict=True, optional=True, doc=_K_V_DOC)

    @property
    def label(self) -> str:
        """The method and its bound (``L2 k=… E_max=…``), `` sampled`` and `` shared`` if so."""
        values = "".join(f" {name}={getattr(self, name):g}" for name in self.shown)
        sampled = " sampled" if self.energy_rate is EnergyRate.SAMPLED else ""
        return f"{self.title or self.method.value}{values}{sampled}{self._shared_suffix}"

    def _passivity_reach(
        self, x2d: FloatArray, v: FloatArray, dt: float, widening: FloatArray | float = 0.0
    ) -> FloatArray:
        """Return the far side ``‖x2d‖/(2k) + r`` of the passivity ball, m/s².

        ``widening`` is added to its squared radius (a tank's ``E/(k dt)``).
        """
        centre, radius_sq = passivity_ball(
            x2d, v, self.k, self.storage_scale(dt), dt, self.energy_rate
        )
        return np.linalg.norm(centre, axis=-1) + np.sqrt(np.maximum(radius_sq + widening, 0.0))


@dataclass(frozen=True)
class _TankLaw(_ProjectedLaw):
    """A projection with an energy tank: its capacity and initial energy."""

    shown = ("k", "E_max")
    E_max: float = parameter(Law.E_max, doc=_E_MAX_DOC)
    E0: float = parameter(Law.E0, doc=_E0_DOC)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.E0 > self.E_max:
            raise ValueError(
                f"E0 must be <= E_max (a tank holds no more than its capacity), "
                f"got E0={self.E0!r}, E_max={self.E_max!r}"
            )


@dataclass(frozen=True)
class PassivityLaw(_ProjectedLaw):
    """The passivity projection (paper §III-C), the baseline.

    Parameters
    ----------
    k : float
        Passivity gain, > 0 (default 1).
    k_v : float, optional
        Storage scale, >= 0 (default ``dt/(2k)``); ``k*k_v/dt`` within
        :func:`~safeteleop.law.limits.ratio_limit` (1, or 1/2 with the sampled rate).
    energy_rate : {"paper", "sampled"}
        The storage rate the supply covers: the paper's ``V̇`` or the sampled loop's exact
        ``ΔV/dt``, with which strict output passivity holds exactly over every prefix of
        the deadbeat loop (default ``"paper"``).
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.PASSIVITY
    projection = "passivity"
    energy_rate: EnergyRate = choice(Law.energy_rate, _RATE_DOC)  # noqa: RUF009 - a field

    def allowed_force(
        self, x2d: FloatArray, v: FloatArray, energy: FloatArray, dt: float
    ) -> FloatArray:
        """Return ``‖x2d‖/(2k) + r``: the far side of the passivity ball, m/s²."""
        return self._passivity_reach(x2d, v, dt)


@dataclass(frozen=True)
class L2Law(_TankLaw):
    """The finite-L2-gain projection with its energy tank (paper §III-D, corrected).

    Parameters
    ----------
    k : float
        Gain parameter, > 0: the L2 gain from ``x2d`` to ``F`` is at most ``1/k``
        (default 1).
    k_v : float, optional
        Storage scale, >= 0 (default ``dt/(2k)``, the paper's choice); ``k*k_v/dt``
        within :func:`~safeteleop.law.limits.ratio_limit` (2, or 1 with the sampled rate).
    E_max : float
        Tank capacity, >= 0; 0 (the default) disables the tank.
    E0 : float
        Initial tank energy, in ``[0, E_max]`` (default 0).
    energy_rate : {"paper", "sampled"}
        The storage rate balanced by the tank (:mod:`safeteleop.law.projection.storage`; default
        ``"paper"``).
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only);
        with shared autonomy the tank carries a debt where the ball is empty
        (docs/theory/shared_autonomy.md).
    """

    method = Method.L2
    title = "L2"
    projection = "l2"
    energy_rate: EnergyRate = choice(Law.energy_rate, _RATE_DOC)  # noqa: RUF009 - a field

    def allowed_force(
        self, x2d: FloatArray, v: FloatArray, energy: FloatArray, dt: float
    ) -> FloatArray:
        """Return the L2 ball's radius ``√((2/k)(E/dt + ‖x2d‖²/(2k) − V̇))``, m/s²."""
        supply = l2_supply(x2d, v, self.k, self.storage_scale(dt), dt, self.energy_rate)
        return np.sqrt(np.maximum(l2_radius_sq(supply, energy, self.k, dt), 0.0))


@dataclass(frozen=True)
class PassivityTankLaw(_TankLaw):
    """The passivity projection with an energy tank (a baseline).

    ``x2dᵀF ≥ V̇ + k‖F‖² − E/Δt``: the passivity ball widened by the tank, and
    ``E⁺ = min(E_max, E + Δt (x2dᵀF − V̇ − k‖F‖²))``.

    Parameters
    ----------
    k, k_v
        As for :class:`PassivityLaw`.
    E_max : float
        Tank capacity, >= 0 (default 0.05).
    E0 : float
        Initial tank energy, in ``[0, E_max]`` (default 0).
    energy_rate : {"paper", "sampled"}
        As for :class:`PassivityLaw`.
    authority : {"operator", "shared"}
        Who flies the UAV (keyword only); with shared autonomy the storage rate is taken
        along the CBF-filtered loop (the energy the filter injects is not accounted: the
        tank stays at or above 0, unlike the L2 law's debt).
    """

    method = Method.PASSIVITY_TANK
    projection = "passivity"
    E_max: float = parameter(0.05, doc=_E_MAX_DOC)
    energy_rate: EnergyRate = choice(Law.energy_rate, _RATE_DOC)  # noqa: RUF009 - a field

    def allowed_force(
        self, x2d: FloatArray, v: FloatArray, energy: FloatArray, dt: float
    ) -> FloatArray:
        """Return the far side of the passivity ball widened by the tank, m/s²."""
        return self._passivity_reach(x2d, v, dt, np.asarray(energy) / (self.k * dt))


@dataclass(frozen=True)
class SaturationLaw(Law):
    """The CBF reference force saturated in norm: ``F_ref · min(1, F_max/‖F_ref‖)``.

    A static bound, no memory.

    Parameters
    ----------
    max_force : float
        Saturation level ``F_max``, m/s², > 0 (default 2).
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.SATURATION
    max_force: float = parameter(2.0, strict=True, doc="saturation level F_max, m/s²")


@dataclass(frozen=True)
class RiskFieldLaw(Law):
    """The parametric risk field (Lam et al. 2009), summed over obstacles.

    Around each obstacle a risk zone whose depth grows with the stopping distance
    ``v_a²/(2 a_max)`` and a look-ahead ``v_a t_ahead``; the force pushes along ``∇h`` with
    magnitude ``F_max · clip(1 − (h − r_c)/(d_stop + d_ahead), 0, 1)``.

    Parameters
    ----------
    max_force : float
        ``F_max``, m/s², > 0 (default 5).
    max_deceleration : float
        ``a_max`` of the stopping distance, m/s², > 0 (default 3).
    look_ahead_s : float
        ``t_ahead``, s, >= 0 (default 1).
    critical_radius_m : float
        ``r_c``: the force is largest inside it, m, >= 0 (default 0.5).
    authority : {"operator", "shared"}
        Who flies the UAV (keyword only): with ``"shared"`` the CBF-filtered command.
    """

    method = Method.RISK_FIELD
    cbf = False
    max_force: float = parameter(5.0, strict=True, doc=_MAX_FORCE_DOC)
    max_deceleration: float = parameter(
        3.0, strict=True, doc="a_max of the stopping distance, m/s²"
    )
    look_ahead_s: float = parameter(1.0, doc="look-ahead time, s")
    critical_radius_m: float = parameter(0.5, doc="radius of the largest force, m")


@dataclass(frozen=True)
class TimeToCollisionLaw(Law):
    """The time-to-collision force (Brandt & Colton 2010), summed over obstacles.

    Magnitude ``F_max · clip(1 − τ/τ_max, 0, 1)`` with ``τ = h / v_a``.

    Parameters
    ----------
    max_force : float
        ``F_max``, m/s², > 0 (default 5).
    horizon_s : float
        ``τ_max``: no force for a longer time to collision, s, > 0 (default 3).
    authority : {"operator", "shared"}
        Who flies the UAV (keyword only): with ``"shared"`` the CBF-filtered command.
    """

    method = Method.TIME_TO_COLLISION
    cbf = False
    max_force: float = parameter(5.0, strict=True, doc=_MAX_FORCE_DOC)
    horizon_s: float = parameter(3.0, strict=True, doc="no force for a longer time to collision, s")


@dataclass(frozen=True)
class NoForceLaw(Law):
    """No force at all (``F = 0``): with shared autonomy, a plain CBF safety filter.

    Parameters
    ----------
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.NONE
    title = "no force"


#: Every law, by method.
LAWS: dict[Method, type[Law]] = {
    law.method: law
    for law in (
        RawLaw,
        PassivityLaw,
        L2Law,
        RiskFieldLaw,
        TimeToCollisionLaw,
        SaturationLaw,
        PassivityTankLaw,
        NoForceLaw,
    )
}
#: The method names, for command-line choices and file checks.
METHODS: tuple[str, ...] = tuple(method.value for method in LAWS)


def law_type(method: Method | str) -> type[Law]:
    """Return the law class of ``method``.

    Parameters
    ----------
    method : Method or str
        ``"raw"``, ``"passivity"``, ``"l2"`` or a baseline's name.

    Returns
    -------
    type
        The :class:`Law` subclass.
    """
    if isinstance(method, str) and method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    return LAWS[Method(method)]


def parameter_names(method: Method | str) -> tuple[str, ...]:
    """Return the names of ``method``'s parameters, in declaration order.

    Parameters
    ----------
    method : Method or str
        The law.

    Returns
    -------
    tuple of str
        The names.
    """
    return tuple(spec.name for spec in dataclasses.fields(law_type(method)))


def make_law(
    method: Method | str, values: Mapping[str, Any] | None = None, *, ignore_unknown: bool = False
) -> Law:
    """Return the law of ``method`` with ``values`` for its parameters.

    Parameters
    ----------
    method : Method or str
        The law.
    values : mapping, optional
        Parameter values (others keep their defaults).
    ignore_unknown : bool
        Drop values the law has no parameter for (a control panel that shows ``k``
        for every law) instead of raising.

    Returns
    -------
    Law
        The law.
    """
    kind = law_type(method)
    names = parameter_names(method)
    given = dict(values or {})
    unknown = sorted(set(given) - set(names))
    if unknown and not ignore_unknown:
        raise ValueError(
            f"{kind.method.value} has no parameter(s) {unknown}; its parameters are {list(names)}"
        )
    return kind(**{name: given[name] for name in names if name in given})
