"""The closed loop: device, operator, plants, faults, network, station and the simulators.

Everything that moves in time around the force law (paper Fig. 1): the haptic device
and its output stage (:mod:`.device`), the simulated operator (:mod:`.operator`), the
plants (:mod:`.plants`, :mod:`.quadrotor`), the watchdogs (:mod:`.faults`), the network
(:mod:`.channel`), the single loop (:mod:`.simulation`) and the batch simulator
(:mod:`.batch`). Imports the law, never the configuration or the apps.
"""

#: The plants a scenario can be flown on (:func:`~safeteleop.loop.plants.make_plant`): the
#: double integrator and the MuJoCo quadrotor. Here, not in :mod:`.plants`, so that a
#: command line can offer them without loading the compiled plant.
PLANTS = ("point", "mujoco")
