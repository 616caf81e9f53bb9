"""Tests of the force law: barriers, the CBF filter, projections, generators, the registry."""
