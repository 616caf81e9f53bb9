"""Tests of logs: writing, reading back, repair."""
