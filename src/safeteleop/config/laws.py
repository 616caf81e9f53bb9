"""Force laws in files: a ``method`` and its parameters, read from the law registry.

A scenario's ``[[conditions]]`` and a sweep's ``[[methods]]`` tables name a method of
:data:`~safeteleop.law.registry.LAWS` and give values for its parameters (and nothing
else: an unknown key is refused). The admissible range of each parameter is the one
the law declares; in a sweep each value may be a list, and lists are crossed.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from typing import Any

from safeteleop.config.toml import Table, checked
from safeteleop.law.authority import Authority
from safeteleop.law.projection.storage import EnergyRate
from safeteleop.law.registry import METHODS, Law, law_type, make_law

RATES = tuple(rate.value for rate in EnergyRate)
AUTHORITIES = tuple(authority.value for authority in Authority)


@dataclass(frozen=True)
class Condition:
    """One force law to fly, under a name.

    Parameters
    ----------
    label : str
        Name in tables, figures and file names (default: the law's own label).
    law : Law
        The law and its parameters.
    """

    label: str
    law: Law

    @classmethod
    def of(cls, law: Law) -> Condition:
        """Return ``law`` under its own label.

        Parameters
        ----------
        law : Law
            The law.

        Returns
        -------
        Condition
            The condition.
        """
        return cls(law.label, law)

    def as_dict(self) -> dict[str, Any]:
        """Return the label, the method and the parameters as plain data."""
        return {"label": self.label, **self.law.as_dict()}


def condition_for(method: str, **values: Any) -> Condition:
    """Return the condition of ``method`` under its own label, from a control panel's values.

    Values the law has no parameter for (``k`` for the raw force) are ignored.

    Parameters
    ----------
    method : str
        The law.
    **values : Any
        Parameter values.

    Returns
    -------
    Condition
        The condition.
    """
    return Condition.of(make_law(method, values, ignore_unknown=True))


def _value(table: Table, spec: dataclasses.Field[Any], value: Any) -> Any:
    """Check one value of parameter ``spec`` read from ``table`` against the law's range."""
    choices = spec.metadata.get("choices")
    if choices is not None:  # a parameter that names one of an enumeration's values
        names = [member.value for member in choices]
        if value not in names:
            table.fail(table.where(spec.name), f"one of {names}", value)
        return value
    probe = Table({spec.name: value}, table.path, table.source)
    return probe.number(
        spec.name, minimum=spec.metadata.get("minimum"), strict=bool(spec.metadata.get("strict"))
    )


def law_values(table: Table, crossed: bool = False) -> tuple[str, list[dict[str, Any]]]:
    """Read ``method`` and its parameters from ``table``.

    Parameters
    ----------
    table : Table
        A ``[[conditions]]`` or ``[[methods]]`` table (its other keys are the caller's).
    crossed : bool
        Whether each parameter may be a list of values (crossed with the others).

    Returns
    -------
    tuple
        The method name and one dictionary of given values per combination.
    """
    method = table.string("method", choices=METHODS)
    options: dict[str, list[Any]] = {}
    for spec in dataclasses.fields(law_type(method)):
        if not table.has(spec.name):
            continue
        given = table.raw(spec.name)
        values = given if crossed and isinstance(given, list) else [given]
        if not values:
            table.fail(table.where(spec.name), "a value or a non-empty list", given)
        options[spec.name] = [_value(table, spec, value) for value in values]
    combinations = [
        dict(zip(options, chosen, strict=True)) for chosen in itertools.product(*options.values())
    ]
    return method, combinations


def law_from(table: Table, method: str, values: dict[str, Any]) -> Law:
    """Return the law of ``method`` with ``values``, its errors named against ``table``.

    Parameters
    ----------
    table : Table
        Where the values came from.
    method : str
        The method.
    values : dict
        Its parameter values.

    Returns
    -------
    Law
        The law.
    """
    law: Law = checked(table, table.path, lambda: make_law(method, values))
    return law
