"""Tests of configuration files: scenarios, sweeps, their schema and limits."""
