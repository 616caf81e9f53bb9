"""Flights the tests share: a population flown by the batch, and one of its hands alone.

Both fly a scenario's device, period and CBF gains from the origin at rest, over its
barriers unless told others; the batch simulator and the single loop take the same
further options (a channel, a nudge, what to record).
"""

import dataclasses

from safeteleop.loop.batch.simulator import simulate_batch
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import DoubleIntegrator
from safeteleop.loop.simulation import simulate


def fly_population(scenario, law, population, duration, barriers=None, **options):
    """``simulate_batch`` of ``law`` with every operator of ``population``."""
    return simulate_batch(
        law,
        scenario.barriers if barriers is None else barriers,
        population,
        scenario.device,
        duration,
        dt=scenario.dt,
        K=scenario.K,
        start_position=[0.0, 0.0],
        **options,
    )


def fly_one(scenario, law, population, i, duration, barriers=None, nudge=None, **options):
    """``simulate`` of ``law`` with operator ``i`` of ``population`` alone, as the batch flies it.

    Its own force scale on the scenario's device, its own hand model and plan (felt with
    ``nudge``, if given), the double integrator.
    """
    device = dataclasses.replace(scenario.device, force_scale=float(population.force_scale[i]))
    operator = SimulatedOperator(population.model(i), population.plan(i), device, nudge=nudge)
    return simulate(
        law,
        scenario.barriers if barriers is None else barriers,
        DoubleIntegrator(2),
        operator,
        device,
        duration,
        dt=scenario.dt,
        K=scenario.K,
        start_position=[0.0, 0.0],
        **options,
    )
