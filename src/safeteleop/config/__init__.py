"""Configuration: TOML files parsed (never evaluated) into validated, frozen dataclasses.

Scenarios (:mod:`.scenario`) and sweeps (:mod:`.sweep`), with the files the package
ships (``scenarios/``, ``sweeps/``). Builds engine objects; the engine never imports it.
"""
