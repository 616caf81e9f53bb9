"""safeteleop: safe and stable haptic teleoperation of UAVs.

A Control Barrier Function gives a warning force ``F_ref``; a finite-L2-gain
projection with an energy tank (or the passivity projection, the baseline)
turns it into a force ``F`` that keeps the person–device–UAV loop stable
(Zhang & Tron, arXiv 2103.11916).
"""

from safeteleop.law.barriers import Barrier, HalfSpace, Sphere, VerticalCylinder
from safeteleop.law.cbf_filter import DEFAULT_K, safe_acceleration
from safeteleop.law.generators import (
    Backend,
    HapticGenerator,
    L2GainGenerator,
    Method,
    PassivityGenerator,
    RawCBFGenerator,
)
from safeteleop.law.l2_gain import l2_projection
from safeteleop.law.passivity import passivity_projection
from safeteleop.law.reference_force import reference_acceleration, reference_force
from safeteleop.law.registry import create_generator
from safeteleop.law.storage import EnergyRate, storage, storage_rate

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_K",
    "Backend",
    "Barrier",
    "EnergyRate",
    "HalfSpace",
    "HapticGenerator",
    "L2GainGenerator",
    "Method",
    "PassivityGenerator",
    "RawCBFGenerator",
    "Sphere",
    "VerticalCylinder",
    "create_generator",
    "l2_projection",
    "passivity_projection",
    "reference_acceleration",
    "reference_force",
    "safe_acceleration",
    "storage",
    "storage_rate",
]
