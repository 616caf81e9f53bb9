"""safeteleop: safe and stable haptic teleoperation of UAVs.

A Control Barrier Function gives a warning force ``F_ref``; a finite-L2-gain
projection with an energy tank (or the passivity projection, the baseline)
turns it into a force ``F`` that keeps the person–device–UAV loop stable
(Zhang & Tron, arXiv 2103.11916).

The names here are the package's stable surface: the law's kernels and generators
(:mod:`safeteleop.law`), the laws of the registry, the two simulators with one
signature style, the pieces of the loop a user plugs together, and the scenario
loader. The layers and what each imports are in ``docs/architecture.md``.
The names load on first use (PEP 562), so ``import safeteleop`` and the command
line start at once, before NumPy and the compiled kernels are imported.
"""

from __future__ import annotations

import importlib

# Not typing's: importing typing (with re and collections) is a third of the time before
# the command line's signal handlers are in place. Type checkers read this name alike.
TYPE_CHECKING = False

if TYPE_CHECKING:
    from safeteleop.config.laws import (
        Condition,
    )
    from safeteleop.config.scenario import Scenario, load_scenario
    from safeteleop.config.toml import ScenarioError
    from safeteleop.law.authority import (
        Authority,
    )
    from safeteleop.law.cbf.barriers import (
        Barrier,
        HalfSpace,
        Sphere,
        VerticalCylinder,
    )
    from safeteleop.law.cbf.filter import (
        DEFAULT_K,
        safe_acceleration,
    )
    from safeteleop.law.cbf.reference_force import (
        reference_acceleration,
        reference_force,
    )
    from safeteleop.law.generators import (
        L2GainGenerator,
        PassivityGenerator,
        RawCBFGenerator,
    )
    from safeteleop.law.projection.l2_gain import (
        l2_bound,
        l2_projection,
    )
    from safeteleop.law.projection.passivity import (
        passivity_projection,
    )
    from safeteleop.law.projection.storage import (
        EnergyRate,
        storage,
        storage_rate,
    )
    from safeteleop.law.registry import (
        LAWS,
        Backend,
        HapticGenerator,
        L2Law,
        Law,
        Method,
        NoForceLaw,
        PassivityLaw,
        PassivityTankLaw,
        RawLaw,
        RiskFieldLaw,
        SaturationLaw,
        TimeToCollisionLaw,
        create_generator,
        make_law,
    )
    from safeteleop.loop.batch.probe import ProbeResult, stability_probe
    from safeteleop.loop.batch.simulator import BatchResult, simulate_batch
    from safeteleop.loop.channel import (
        Channel,
        ChannelModel,
    )
    from safeteleop.loop.device import (
        DeviceProfile,
        ForceOutput,
    )
    from safeteleop.loop.faults import (
        FaultHandler,
        FaultPolicy,
    )
    from safeteleop.loop.operator import (
        IntentionPlan,
        Nudge,
        OperatorModel,
        SimulatedOperator,
        small_gain_number,
    )
    from safeteleop.loop.plants import (
        DoubleIntegrator,
        Gust,
        Plant,
    )
    from safeteleop.loop.population import (
        OperatorPopulation,
        sample_population,
    )
    from safeteleop.loop.simulation import (
        SimulationResult,
        shadow_forces,
        simulate,
    )
    from safeteleop.loop.station import (
        ClosedLoop,
        Station,
    )


_MODULES = {
    "safeteleop.config.laws": ("Condition",),
    "safeteleop.config.scenario": (
        "Scenario",
        "load_scenario",
    ),
    "safeteleop.config.toml": ("ScenarioError",),
    "safeteleop.law.authority": ("Authority",),
    "safeteleop.law.cbf.barriers": (
        "Barrier",
        "HalfSpace",
        "Sphere",
        "VerticalCylinder",
    ),
    "safeteleop.law.cbf.filter": (
        "DEFAULT_K",
        "safe_acceleration",
    ),
    "safeteleop.law.cbf.reference_force": (
        "reference_acceleration",
        "reference_force",
    ),
    "safeteleop.law.generators": (
        "L2GainGenerator",
        "PassivityGenerator",
        "RawCBFGenerator",
    ),
    "safeteleop.law.projection.l2_gain": (
        "l2_bound",
        "l2_projection",
    ),
    "safeteleop.law.projection.passivity": ("passivity_projection",),
    "safeteleop.law.projection.storage": (
        "EnergyRate",
        "storage",
        "storage_rate",
    ),
    "safeteleop.law.registry": (
        "LAWS",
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
        "make_law",
    ),
    "safeteleop.loop.batch.probe": (
        "ProbeResult",
        "stability_probe",
    ),
    "safeteleop.loop.batch.simulator": (
        "BatchResult",
        "simulate_batch",
    ),
    "safeteleop.loop.channel": (
        "Channel",
        "ChannelModel",
    ),
    "safeteleop.loop.device": (
        "DeviceProfile",
        "ForceOutput",
    ),
    "safeteleop.loop.faults": (
        "FaultHandler",
        "FaultPolicy",
    ),
    "safeteleop.loop.operator": (
        "IntentionPlan",
        "Nudge",
        "OperatorModel",
        "SimulatedOperator",
        "small_gain_number",
    ),
    "safeteleop.loop.plants": (
        "DoubleIntegrator",
        "Gust",
        "Plant",
    ),
    "safeteleop.loop.population": (
        "OperatorPopulation",
        "sample_population",
    ),
    "safeteleop.loop.simulation": (
        "SimulationResult",
        "shadow_forces",
        "simulate",
    ),
    "safeteleop.loop.station": (
        "ClosedLoop",
        "Station",
    ),
}
_HOME = {name: module for module, names in _MODULES.items() for name in names}


__all__ = [
    "DEFAULT_K",
    "LAWS",
    "Authority",
    "Backend",
    "Barrier",
    "BatchResult",
    "Channel",
    "ChannelModel",
    "ClosedLoop",
    "Condition",
    "DeviceProfile",
    "DoubleIntegrator",
    "EnergyRate",
    "FaultHandler",
    "FaultPolicy",
    "ForceOutput",
    "Gust",
    "HalfSpace",
    "HapticGenerator",
    "IntentionPlan",
    "L2GainGenerator",
    "L2Law",
    "Law",
    "Method",
    "NoForceLaw",
    "Nudge",
    "OperatorModel",
    "OperatorPopulation",
    "PassivityGenerator",
    "PassivityLaw",
    "PassivityTankLaw",
    "Plant",
    "ProbeResult",
    "RawCBFGenerator",
    "RawLaw",
    "RiskFieldLaw",
    "SaturationLaw",
    "Scenario",
    "ScenarioError",
    "SimulatedOperator",
    "SimulationResult",
    "Sphere",
    "Station",
    "TimeToCollisionLaw",
    "VerticalCylinder",
    "create_generator",
    "l2_bound",
    "l2_projection",
    "load_scenario",
    "make_law",
    "passivity_projection",
    "reference_acceleration",
    "reference_force",
    "safe_acceleration",
    "sample_population",
    "shadow_forces",
    "simulate",
    "simulate_batch",
    "small_gain_number",
    "stability_probe",
    "storage",
    "storage_rate",
]


def __getattr__(name: str) -> object:
    """Import a public name from the module it lives in, on first use.

    ``__version__`` is the installed distribution's (``pyproject.toml``'s, the one place
    it is written), read on first use too.
    """
    if name == "__version__":
        from importlib.metadata import version

        return version("safeteleop")
    try:
        module = _HOME[name]
    except KeyError:
        raise AttributeError(f"module 'safeteleop' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_HOME])
