"""What a loop needs of a force law: the law's name, the kernels' backend, the generator.

Every force law is one :class:`Method`; its generator runs on one :class:`Backend` and
offers a loop the :class:`HapticGenerator` protocol — the simulation loop, the batch
simulator, the live loop and the ROS nodes call nothing else. Every generator
derives from :class:`LawGenerator`, which ties it to its law. The laws and their
parameters are in :mod:`.laws`, the generators in :mod:`.generators` and
:mod:`.baselines`.
"""

from __future__ import annotations

import dataclasses
import enum
from operator import attrgetter
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

from safeteleop import validation
from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


class Method(enum.Enum):
    """The force-feedback laws: the paper's experiment and the baselines of its related work."""

    RAW = "raw"
    PASSIVITY = "passivity"
    L2 = "l2"
    #: Baselines of the related work (:mod:`safeteleop.law.baselines`).
    RISK_FIELD = "risk_field"
    TIME_TO_COLLISION = "time_to_collision"
    SATURATION = "saturation"
    PASSIVITY_TANK = "passivity_tank"
    #: No force (with shared autonomy: a plain CBF safety filter).
    NONE = "none"


class Backend(validation.Choice):
    """Which implementation of the kernels a generator runs."""

    NUMBA = "numba"
    NUMPY = "numpy"


@runtime_checkable
class HapticGenerator(Protocol):
    """What a control loop needs of a force-feedback law."""

    method: Method
    dt: float

    def step(
        self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike, paused: ArrayLike | None = None
    ) -> FloatArray:
        """Advance one control period and return the rendered force ``F`` (m/s²).

        Loops where ``paused`` (batch shape) are in the safe state: zero force and
        reference force, the tank kept as it was.
        """
        ...

    @property
    def energy(self) -> FloatArray:
        """Tank energy after the last step (zeros for methods without a tank)."""
        ...

    @property
    def reference_force(self) -> FloatArray:
        """``F_ref`` of the last step (m/s²)."""
        ...

    @property
    def command(self) -> FloatArray:
        """The velocity command the UAV flies after the last step (m/s).

        The person's ``x2d``, or with shared autonomy the CBF-filtered ``x2d + dt·F_ref``,
        never faster than the generator's command limit.
        """
        ...

    def reset(self) -> None:
        """Return to the initial state (tank at ``E0``, no last step)."""
        ...


def fixed_parameter(name: str, doc: str) -> Any:
    """Return a parameter read as an attribute, fixed at construction (stored as ``_name``).

    Its getter is C (``attrgetter``), as fast as a plain attribute; setting it raises, as
    a changed parameter would bypass the constructor's checks and the one-sample path's
    constants.
    """

    def refuse(self: object, value: object) -> None:
        raise AttributeError(
            f"{name} is fixed when the generator is made; make a new generator (got {value!r})"
        )

    return property(attrgetter(f"_{name}"), refuse, doc=doc)


class LawGenerator:
    """What every generator shares: the law it runs, registered for it at class creation.

    A generator class names its law (``class L2GainGenerator(CBFGenerator, law=L2Law)``):
    the law's :meth:`~safeteleop.law.laws.Law.create` then builds it, and the generator
    takes that law, or the law's own keyword arguments (``k=…``, ``E_max=…``), which it
    forwards to the law: the parameters and their defaults are the law's alone.
    """

    law_type: ClassVar[Any]  # a Law subclass (safeteleop.law.laws)
    method: ClassVar[Method]

    def __init_subclass__(cls, law: Any = None, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if law is not None:
            cls.law_type = law
            cls.method = law.method
            law.generator = cls

    def __getattr__(self, name: str) -> Any:
        """Read a parameter of the law as the generator's own (``generator.max_force``)."""
        law = self.__dict__.get("law", self.__dict__.get("_law"))
        if law is not None and name in law.__dataclass_fields__:
            return getattr(law, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @classmethod
    def _law_of(cls, law: Any, parameters: dict[str, Any]) -> Any:
        """Return ``law``, or the generator's law made of ``parameters`` (not both)."""
        if law is None:
            names = [spec.name for spec in dataclasses.fields(cls.law_type)]
            unknown = sorted(set(parameters) - set(names))
            if unknown:
                raise TypeError(
                    f"{cls.__name__} has no parameter(s) {unknown}; its law's "
                    f"parameters are {names}"
                )
            return cls.law_type(**parameters)
        if parameters:
            raise TypeError(
                f"{cls.__name__}: give the law or its parameters, not both (got "
                f"{type(law).__name__} and {sorted(parameters)})"
            )
        if type(law) is not cls.law_type:
            raise ValueError(
                f"law must be a {cls.law_type.__name__} for {cls.__name__}, got "
                f"{type(law).__name__}"
            )
        return law
