"""The registry of force laws: each law's method, parameters, label and generator, once.

A law is a frozen dataclass of its parameters (:class:`RawLaw`, :class:`PassivityLaw`,
:class:`L2Law` — the paper's three — and the related-work baselines). It names its
:class:`~safeteleop.law.generators.Method`, the generator class that runs it, whether
the paper's L2 inequality holds for it, and its label; :meth:`Law.create` builds the
generator. Everything that lists or parses laws — scenario and sweep files, the command
line's choices, labels in tables — reads :data:`LAWS`; nothing else dispatches on the
method.

Parameter defaults are the generator constructors' own (read from their signatures), so
``L2Law().create(...)`` and ``L2GainGenerator(...)`` mean the same law. Each parameter
carries its admissible range as field metadata (``minimum``, ``strict``), which the
dataclass checks and the configuration layer reports against the file's field.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from safeteleop import validation
from safeteleop.law.authority import Authority
from safeteleop.law.barriers import Barrier
from safeteleop.law.baselines import (
    NoForceGenerator,
    PassivityTankGenerator,
    RiskFieldGenerator,
    SaturationGenerator,
    TimeToCollisionGenerator,
)
from safeteleop.law.cbf_filter import DEFAULT_K
from safeteleop.law.generators import (
    Backend,
    CBFGenerator,
    HapticGenerator,
    L2GainGenerator,
    Method,
    PassivityGenerator,
    RawCBFGenerator,
)
from safeteleop.law.l2_gain import l2_radius_sq
from safeteleop.law.passivity import passivity_ball
from safeteleop.law.storage import EnergyRate, default_storage_scale
from safeteleop.validation import FloatArray


def parameter(generator: type, name: str, minimum: float | None = 0.0,
              strict: bool = False, optional: bool = False) -> Any:
    """Return the dataclass field of a law parameter, defaulting to the generator's own.

    Parameters
    ----------
    generator : type
        The generator class whose constructor takes the parameter.
    name : str
        The keyword.
    minimum : float, optional
        Smallest admissible value (None: any finite number).
    strict : bool
        Whether ``minimum`` itself is excluded.
    optional : bool
        Whether None is admissible (meaning the generator's default rule).

    Returns
    -------
    dataclasses.Field
        The field (:func:`safeteleop.validation.bounded`).
    """
    return validation.bounded(default_of(generator, name), minimum, strict, optional)


def default_of(generator: type, name: str) -> Any:
    """Return the default of keyword ``name`` of the ``generator`` class's constructor.

    Parameters
    ----------
    generator : type
        The generator class.
    name : str
        The keyword.

    Returns
    -------
    Any
        Its default.
    """
    return inspect.signature(generator).parameters[name].default


@dataclass(frozen=True)
class _Flown:
    """Who flies the UAV, a field of every law (keyword-only, after its own parameters)."""

    authority: Authority = field(default=Authority.OPERATOR, kw_only=True)


class Law(_Flown):
    """Base of every law's parameter dataclass (see the module docstring).

    The parameters of the L2 bound ``∫‖F‖²dt ≤ (1/k²)∫‖x2d‖²dt + (2/k)(V(0) + E0)``
    are attributes of every law: a law without a gain parameter or a tank is measured
    against ``k = 1``, ``E0 = 0`` and the paper's storage scale, and guarantees nothing
    (:attr:`guaranteed` False).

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
    generator: ClassVar[Any]
    #: Whether the paper's L2 inequality holds by construction (a projected law).
    guaranteed: ClassVar[bool] = False
    #: Whether the generator is built on the CBF reference force (takes ``K``, ``backend``).
    cbf: ClassVar[bool] = True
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
    def label(self) -> str:
        """Name in tables, figures and file names: the method and its non-default values."""
        changed = [f" {spec.name}={getattr(self, spec.name):g}"
                   for spec in dataclasses.fields(self)
                   if spec.name != "authority" and getattr(self, spec.name) != spec.default]
        return self.method.value + "".join(changed) + self._shared_suffix

    @property
    def _shared_suffix(self) -> str:
        return " shared" if self.authority is Authority.SHARED else ""

    def storage_scale(self, dt: float) -> float:
        """Return ``k_v`` for control period ``dt`` (s): the law's, or the paper's ``dt/(2k)``."""
        return default_storage_scale(dt, self.k) if self.k_v is None else self.k_v

    def allowed_force(self, x2d: FloatArray, v: FloatArray, energy: FloatArray,
                      dt: float) -> FloatArray:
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

    def create(self, barriers: Barrier | Sequence[Barrier], dt: float,
               K: Sequence[float] = DEFAULT_K,
               backend: Backend | str = Backend.NUMBA) -> HapticGenerator:
        """Return a fresh generator of this law.

        Parameters
        ----------
        barriers : Barrier or sequence of Barrier
            The obstacles.
        dt : float
            Control period, s.
        K : pair of float
            CBF gains (laws on the CBF force only).
        backend : {"numba", "numpy"}
            Kernel implementation (laws on the CBF force only).

        Returns
        -------
        HapticGenerator
            The generator.
        """
        options: dict[str, Any] = {spec.name: getattr(self, spec.name)
                                   for spec in dataclasses.fields(self)}
        options.update(K=K)  # every law: with shared autonomy the UAV flies the CBF filter
        if self.cbf:
            options.update(backend=backend)
        generator: HapticGenerator = self.generator(barriers, dt, **options)
        return generator

    def as_dict(self) -> dict[str, Any]:
        """Return the method and the parameters as plain data (the bound's first)."""
        own = {spec.name: getattr(self, spec.name)
               for spec in dataclasses.fields(self)
               if spec.name not in ("k", "E_max", "E0", "energy_rate", "k_v", "authority")}
        return {"method": self.method.value, "authority": self.authority.value, "k": self.k,
                "E_max": self.E_max, "E0": self.E0, "energy_rate": self.energy_rate.value,
                **own}


def _rate_suffix(energy_rate: EnergyRate) -> str:
    return " sampled" if energy_rate is EnergyRate.SAMPLED else ""


@dataclass(frozen=True)
class RawLaw(Law):
    """``F = F_ref``: the CBF reference force rendered as is (no guarantee).

    Parameters
    ----------
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.RAW
    generator = RawCBFGenerator

    @property
    def label(self) -> str:
        """``raw CBF`` (`` shared`` with shared autonomy)."""
        return "raw CBF" + self._shared_suffix


@dataclass(frozen=True)
class _ProjectedLaw(Law):
    """A projection of the CBF force, with the paper's guarantee: its gain and storage scale.

    The defaults are :class:`~safeteleop.law.generators.CBFGenerator`'s, which every
    projected generator shares (tested).
    """

    guaranteed = True
    k: float = parameter(CBFGenerator, "k", strict=True)
    k_v: float | None = parameter(CBFGenerator, "k_v", optional=True)


@dataclass(frozen=True)
class _TankLaw(_ProjectedLaw):
    """A projection with an energy tank: its capacity and initial energy."""

    E_max: float = parameter(CBFGenerator, "E_max")
    E0: float = parameter(CBFGenerator, "E0")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.E0 > self.E_max:
            raise ValueError(f"E0 must be <= E_max (a tank holds no more than its capacity), "
                             f"got E0={self.E0!r}, E_max={self.E_max!r}")


@dataclass(frozen=True)
class PassivityLaw(_ProjectedLaw):
    """The passivity projection (paper §III-C), the baseline.

    Parameters
    ----------
    k, k_v, energy_rate
        As for :class:`~safeteleop.law.generators.PassivityGenerator`.
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.PASSIVITY
    generator = PassivityGenerator
    energy_rate: EnergyRate = default_of(  # noqa: RUF009 - an enum member, immutable
        PassivityGenerator, "energy_rate")

    def allowed_force(self, x2d: FloatArray, v: FloatArray, energy: FloatArray,
                      dt: float) -> FloatArray:
        """Return ``‖x2d‖/(2k) + r``: the far side of the passivity ball, m/s²."""
        centre, radius_sq = passivity_ball(x2d, v, self.k, self.storage_scale(dt), dt,
                                           self.energy_rate)
        return np.linalg.norm(centre, axis=-1) + np.sqrt(np.maximum(radius_sq, 0.0))

    @property
    def label(self) -> str:
        """``passivity k=…``, with `` sampled`` for the sampled energy rate."""
        return f"passivity k={self.k:g}{_rate_suffix(self.energy_rate)}{self._shared_suffix}"


@dataclass(frozen=True)
class L2Law(_TankLaw):
    """The finite-L2-gain projection with its energy tank (paper §III-D, corrected).

    Parameters
    ----------
    k, k_v, E_max, E0, energy_rate
        As for :class:`~safeteleop.law.generators.L2GainGenerator`.
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.L2
    generator = L2GainGenerator
    energy_rate: EnergyRate = default_of(  # noqa: RUF009 - an enum member, immutable
        L2GainGenerator, "energy_rate")

    def allowed_force(self, x2d: FloatArray, v: FloatArray, energy: FloatArray,
                      dt: float) -> FloatArray:
        """Return the L2 ball's radius ``√((2/k)(E/dt + ‖x2d‖²/(2k) − V̇))``, m/s²."""
        return np.sqrt(np.maximum(l2_radius_sq(x2d, v, energy, self.k, self.storage_scale(dt),
                                               dt, self.energy_rate), 0.0))

    @property
    def label(self) -> str:
        """``L2 k=… E_max=…``, with `` sampled`` for the sampled energy rate."""
        return (f"L2 k={self.k:g} E_max={self.E_max:g}{_rate_suffix(self.energy_rate)}"
                f"{self._shared_suffix}")


@dataclass(frozen=True)
class PassivityTankLaw(_TankLaw):
    """The passivity projection with an energy tank (a baseline).

    Parameters
    ----------
    k, k_v, E_max, E0, energy_rate
        As for :class:`~safeteleop.law.baselines.PassivityTankGenerator`.
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.PASSIVITY_TANK
    generator = PassivityTankGenerator
    E_max: float = parameter(PassivityTankGenerator, "E_max")
    energy_rate: EnergyRate = default_of(  # noqa: RUF009 - an enum member, immutable
        PassivityTankGenerator, "energy_rate")

    def allowed_force(self, x2d: FloatArray, v: FloatArray, energy: FloatArray,
                      dt: float) -> FloatArray:
        """Return the far side of the passivity ball widened by the tank, m/s²."""
        centre, radius_sq = passivity_ball(x2d, v, self.k, self.storage_scale(dt), dt,
                                           self.energy_rate)
        widened = radius_sq + np.asarray(energy) / (self.k * dt)
        return np.linalg.norm(centre, axis=-1) + np.sqrt(np.maximum(widened, 0.0))

    @property
    def label(self) -> str:
        """``passivity_tank k=… E_max=…``, with `` sampled`` for the sampled rate."""
        return (f"passivity_tank k={self.k:g} E_max={self.E_max:g}"
                f"{_rate_suffix(self.energy_rate)}{self._shared_suffix}")


@dataclass(frozen=True)
class SaturationLaw(Law):
    """The CBF reference force saturated in norm (a static bound, no memory).

    Parameters
    ----------
    max_force
        As for :class:`~safeteleop.law.baselines.SaturationGenerator`.
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.SATURATION
    generator = SaturationGenerator
    max_force: float = parameter(SaturationGenerator, "max_force", strict=True)


@dataclass(frozen=True)
class RiskFieldLaw(Law):
    """The parametric risk field (Lam et al. 2009).

    Parameters
    ----------
    max_force, max_deceleration, look_ahead_s, critical_radius_m
        As for :class:`~safeteleop.law.baselines.RiskFieldGenerator`.
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.RISK_FIELD
    generator = RiskFieldGenerator
    cbf = False
    max_force: float = parameter(RiskFieldGenerator, "max_force", strict=True)
    max_deceleration: float = parameter(RiskFieldGenerator, "max_deceleration", strict=True)
    look_ahead_s: float = parameter(RiskFieldGenerator, "look_ahead_s")
    critical_radius_m: float = parameter(RiskFieldGenerator, "critical_radius_m")


@dataclass(frozen=True)
class TimeToCollisionLaw(Law):
    """The time-to-collision force (Brandt & Colton 2010).

    Parameters
    ----------
    max_force, horizon_s
        As for :class:`~safeteleop.law.baselines.TimeToCollisionGenerator`.
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.TIME_TO_COLLISION
    generator = TimeToCollisionGenerator
    cbf = False
    max_force: float = parameter(TimeToCollisionGenerator, "max_force", strict=True)
    horizon_s: float = parameter(TimeToCollisionGenerator, "horizon_s", strict=True)


@dataclass(frozen=True)
class NoForceLaw(Law):
    """No force at all (``F = 0``): with shared autonomy, a plain CBF safety filter.

    Parameters
    ----------
    authority : {"operator", "shared"}
        Who flies the UAV (:class:`~safeteleop.law.authority.Authority`; keyword only).
    """

    method = Method.NONE
    generator = NoForceGenerator

    @property
    def label(self) -> str:
        """``no force`` (`` shared`` with shared autonomy)."""
        return "no force" + self._shared_suffix


#: Every law, by method.
LAWS: dict[Method, type[Law]] = {law.method: law for law in (
    RawLaw, PassivityLaw, L2Law, RiskFieldLaw, TimeToCollisionLaw, SaturationLaw,
    PassivityTankLaw, NoForceLaw)}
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


def make_law(method: Method | str, values: Mapping[str, Any] | None = None, *,
             ignore_unknown: bool = False) -> Law:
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
        raise ValueError(f"{kind.method.value} has no parameter(s) {unknown}; "
                         f"its parameters are {list(names)}")
    return kind(**{name: given[name] for name in names if name in given})


def create_generator(method: Method | str, barriers: Barrier | Sequence[Barrier],
                     dt: float, **options: Any) -> HapticGenerator:
    """Return the generator of ``method`` built with the generator class's own options.

    Parameters
    ----------
    method : Method or str
        The force-feedback law.
    barriers : Barrier or sequence of Barrier
        The obstacles.
    dt : float
        Control period in seconds.
    **options : Any
        Keyword options of the generator class.

    Returns
    -------
    HapticGenerator
        A new generator.
    """
    generator: HapticGenerator = law_type(method).generator(barriers, dt, **options)
    return generator
