"""Tests of the studies: the paper reproduced, characteristics, sweeps, reference numbers."""
