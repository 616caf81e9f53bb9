"""The batch simulator: many closed loops at once, and the stability probe built on it.

:mod:`.simulator` (:func:`~.simulator.simulate_batch`, one law over a population of
operators), :mod:`.probe` (the response to a push) and :mod:`.kernels` (the compiled
servo-rate kernels of hand, device and plant).
"""
