"""Tests of the closed loop: device, operator, plants, faults, network, the loops."""
