"""The registry of force laws: every law of :mod:`.laws` with the generator that runs it.

Importing this module registers every generator class with its law (the generators of
:mod:`.generators` and :mod:`.baselines` name their law when they are defined), so that
``L2Law(...).create(barriers, dt)`` builds an :class:`~safeteleop.law.generators.L2GainGenerator`.
The layers above the law (the loop, the configuration, the studies, the apps) take the
laws from here; the law's own modules take them from :mod:`.laws`, where each parameter
and its default is declared.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from safeteleop.law import baselines, generators  # noqa: F401 - they register with the laws
from safeteleop.law.cbf.barriers import Barrier
from safeteleop.law.laws import (
    LAWS,
    METHODS,
    L2Law,
    Law,
    NoForceLaw,
    PassivityLaw,
    PassivityTankLaw,
    RawLaw,
    RiskFieldLaw,
    SaturationLaw,
    TimeToCollisionLaw,
    law_type,
    make_law,
    parameter_names,
)
from safeteleop.law.protocol import Backend, HapticGenerator, Method

__all__ = [
    "GENERATORS",
    "LAWS",
    "METHODS",
    "Backend",
    "HapticGenerator",
    "L2Law",
    "Law",
    "Method",
    "NoForceLaw",
    "PassivityLaw",
    "PassivityTankLaw",
    "RawLaw",
    "RiskFieldLaw",
    "SaturationLaw",
    "TimeToCollisionLaw",
    "create_generator",
    "law_type",
    "make_law",
    "parameter_names",
]

#: The generator class of every method (each registered by its own class statement).
GENERATORS: dict[Method, type] = {method: law.generator for method, law in LAWS.items()}


def create_generator(
    method: Method | str, barriers: Barrier | Sequence[Barrier], dt: float, **options: Any
) -> HapticGenerator:
    """Return the generator of ``method`` built with its law's parameters as keywords.

    Parameters
    ----------
    method : Method or str
        The force-feedback law.
    barriers : Barrier or sequence of Barrier
        The obstacles.
    dt : float
        Control period in seconds.
    **options : Any
        ``K``, ``backend`` and the law's parameters (``k=…``, ``E_max=…``).

    Returns
    -------
    HapticGenerator
        A new generator.
    """
    generator: HapticGenerator = GENERATORS[law_type(method).method](barriers, dt, **options)
    return generator
