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
from dataclasses import dataclass
from typing import Any, ClassVar

from safeteleop import validation
from safeteleop.law.barriers import Barrier
from safeteleop.law.baselines import (
    PassivityTankGenerator,
    RiskFieldGenerator,
    SaturationGenerator,
    TimeToCollisionGenerator,
)
from safeteleop.law.cbf_filter import DEFAULT_K
from safeteleop.law.generators import (
    Backend,
    HapticGenerator,
    L2GainGenerator,
    Method,
    PassivityGenerator,
    RawCBFGenerator,
)
from safeteleop.law.storage import EnergyRate, default_storage_scale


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
        The field, with its range as metadata.
    """
    default = inspect.signature(generator).parameters[name].default
    return dataclasses.field(default=default, metadata={
        "minimum": minimum, "strict": strict, "optional": optional})


class Law:
    """Base of every law's parameter dataclass (see the module docstring).

    The parameters of the L2 bound ``∫‖F‖²dt ≤ (1/k²)∫‖x2d‖²dt + (2/k)(V(0) + E0)``
    are attributes of every law: a law without a gain parameter or a tank is measured
    against ``k = 1``, ``E0 = 0`` and the paper's storage scale, and guarantees nothing
    (:attr:`guaranteed` False).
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
        for spec in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, spec.name)
            if spec.name == "energy_rate":
                object.__setattr__(self, spec.name, EnergyRate.parse(value))
                continue
            if value is None and spec.metadata.get("optional"):
                continue
            number = validation.real(spec.name, value)
            minimum, strict = spec.metadata.get("minimum"), spec.metadata.get("strict")
            if minimum is not None and (number <= minimum if strict else number < minimum):
                raise ValueError(f"{spec.name} must be {'>' if strict else '>='} {minimum:g}, "
                                 f"got {value!r}")
            object.__setattr__(self, spec.name, number)

    @property
    def label(self) -> str:
        """Name in tables, figures and file names: the method and its non-default values."""
        changed = [f" {spec.name}={getattr(self, spec.name):g}"
                   for spec in dataclasses.fields(self)  # type: ignore[arg-type]
                   if getattr(self, spec.name) != spec.default]
        return self.method.value + "".join(changed)

    def storage_scale(self, dt: float) -> float:
        """Return ``k_v`` for control period ``dt`` (default the paper's ``dt/(2k)``).

        Parameters
        ----------
        dt : float
            Control period, s.

        Returns
        -------
        float
            The storage scale.
        """
        return default_storage_scale(dt, self.k) if self.k_v is None else self.k_v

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
                                   for spec in dataclasses.fields(self)}  # type: ignore[arg-type]
        if self.cbf:
            options.update(K=K, backend=backend)
        generator: HapticGenerator = self.generator(barriers, dt, **options)
        return generator

    def as_dict(self) -> dict[str, Any]:
        """Return the method and the parameters as plain data (the bound's first)."""
        own = {spec.name: getattr(self, spec.name)
               for spec in dataclasses.fields(self)  # type: ignore[arg-type]
               if spec.name not in ("k", "E_max", "E0", "energy_rate", "k_v")}
        return {"method": self.method.value, "k": self.k, "E_max": self.E_max, "E0": self.E0,
                "energy_rate": self.energy_rate.value, **own}


@dataclass(frozen=True)
class RawLaw(Law):
    """``F = F_ref``: the CBF reference force rendered as is (no guarantee)."""

    method = Method.RAW
    generator = RawCBFGenerator

    @property
    def label(self) -> str:
        """``raw CBF``."""
        return "raw CBF"


@dataclass(frozen=True)
class PassivityLaw(Law):
    """The passivity projection (paper §III-C), the baseline."""

    method = Method.PASSIVITY
    generator = PassivityGenerator
    guaranteed = True
    k: float = parameter(PassivityGenerator, "k", strict=True)
    k_v: float | None = parameter(PassivityGenerator, "k_v", optional=True)

    @property
    def label(self) -> str:
        """``passivity k=…``."""
        return f"passivity k={self.k:g}"


@dataclass(frozen=True)
class L2Law(Law):
    """The finite-L2-gain projection with its energy tank (paper §III-D, corrected)."""

    method = Method.L2
    generator = L2GainGenerator
    guaranteed = True
    k: float = parameter(L2GainGenerator, "k", strict=True)
    E_max: float = parameter(L2GainGenerator, "E_max")
    E0: float = parameter(L2GainGenerator, "E0")
    energy_rate: EnergyRate = parameter(  # noqa: RUF009 - a Field, with the generator's default
        L2GainGenerator, "energy_rate", minimum=None)
    k_v: float | None = parameter(L2GainGenerator, "k_v", optional=True)

    @property
    def label(self) -> str:
        """``L2 k=… E_max=…``, with `` sampled`` for the sampled energy rate."""
        suffix = " sampled" if self.energy_rate is EnergyRate.SAMPLED else ""
        return f"L2 k={self.k:g} E_max={self.E_max:g}{suffix}"


@dataclass(frozen=True)
class PassivityTankLaw(Law):
    """The passivity projection with an energy tank (a baseline)."""

    method = Method.PASSIVITY_TANK
    generator = PassivityTankGenerator
    guaranteed = True
    k: float = parameter(PassivityTankGenerator, "k", strict=True)
    E_max: float = parameter(PassivityTankGenerator, "E_max")
    E0: float = parameter(PassivityTankGenerator, "E0")
    k_v: float | None = parameter(PassivityTankGenerator, "k_v", optional=True)

    @property
    def label(self) -> str:
        """``passivity_tank k=… E_max=…``."""
        return f"passivity_tank k={self.k:g} E_max={self.E_max:g}"


@dataclass(frozen=True)
class SaturationLaw(Law):
    """The CBF reference force saturated in norm (a static bound, no memory)."""

    method = Method.SATURATION
    generator = SaturationGenerator
    max_force: float = parameter(SaturationGenerator, "max_force", strict=True)


@dataclass(frozen=True)
class RiskFieldLaw(Law):
    """The parametric risk field (Lam et al. 2009)."""

    method = Method.RISK_FIELD
    generator = RiskFieldGenerator
    cbf = False
    max_force: float = parameter(RiskFieldGenerator, "max_force", strict=True)
    max_deceleration: float = parameter(RiskFieldGenerator, "max_deceleration", strict=True)
    look_ahead_s: float = parameter(RiskFieldGenerator, "look_ahead_s")
    critical_radius_m: float = parameter(RiskFieldGenerator, "critical_radius_m")


@dataclass(frozen=True)
class TimeToCollisionLaw(Law):
    """The time-to-collision force (Brandt & Colton 2010)."""

    method = Method.TIME_TO_COLLISION
    generator = TimeToCollisionGenerator
    cbf = False
    max_force: float = parameter(TimeToCollisionGenerator, "max_force", strict=True)
    horizon_s: float = parameter(TimeToCollisionGenerator, "horizon_s", strict=True)


#: Every law, by method.
LAWS: dict[Method, type[Law]] = {law.method: law for law in (
    RawLaw, PassivityLaw, L2Law, RiskFieldLaw, TimeToCollisionLaw, SaturationLaw,
    PassivityTankLaw)}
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
    return tuple(spec.name for spec in dataclasses.fields(law_type(method)))  # type: ignore[arg-type]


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
