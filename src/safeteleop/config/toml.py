"""TOML files read as data: a table reader whose errors name the file and the field.

Every configuration file of the package (scenarios, sweeps) is parsed with
:mod:`tomllib` — never evaluated — and read through :class:`Table`, which tracks the
dotted path of each field so that a bad value is reported as
``FILE: field 'operator.mass_kg': expected a finite number > 0, got -1``, and unknown
fields are refused (:meth:`Table.finish`).
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from safeteleop.law import limits

if TYPE_CHECKING:
    from safeteleop.config.schema import Key

#: The largest magnitude of any number in a scenario or sweep file, unless its field says
#: less (:data:`~safeteleop.law.limits.LIMITS`, "parameter magnitude").
LARGEST = limits.LARGEST


class ScenarioError(ValueError):
    """A configuration file (scenario or sweep) that does not describe a valid experiment."""


#: Largest configuration file read, bytes.
MAX_BYTES = 1 << 20
#: Deepest nesting of arrays and inline tables, and of the parsed tables.
MAX_DEPTH = 64
#: Most parts of one dotted key (``a.b.c`` has 3).
MAX_KEY_PARTS = 64
_SPECIAL = re.compile(r"[#\"']")
#: What cannot be part of a dotted key: the skeleton splits into candidate keys on it.
_NOT_KEY = re.compile(r"[^A-Za-z0-9_\-. \t]+")


def _outside_strings(text: str) -> str:
    """Return ``text`` with every string replaced by ``s`` and every comment removed.

    The structure TOML's parser recurses on — keys, brackets, braces — stays, so its size
    can be checked before the parser sees it.
    """
    out: list[str] = []
    i, n = 0, len(text)
    while i < n:
        j = _SPECIAL.search(text, i)
        if j is None:
            out.append(text[i:])
            break
        start = j.start()
        out.append(text[i:start])
        char = text[start]
        if char == "#":
            end = text.find("\n", start)
            i = n if end < 0 else end
            continue
        quote = text[start : start + 3] if text[start : start + 3] in ('"""', "'''") else char
        end = _string_end(text, start + len(quote), quote)
        out.append("s")
        i = end
    return "".join(out)


def _string_end(text: str, i: int, quote: str) -> int:
    """Index just after the string opened by ``quote`` whose content starts at ``i``."""
    escapes = quote[0] == '"'
    while True:
        end = text.find(quote, i)
        if end < 0:
            return len(text)
        backslashes = 0
        while escapes and end - backslashes - 1 >= i and text[end - backslashes - 1] == "\\":
            backslashes += 1
        if backslashes % 2 == 0:
            return end + len(quote)
        i = end + 1


def _check_structure(source: Path, text: str) -> None:
    """Refuse nesting and dotted keys deep enough to exhaust the parser (before it runs)."""
    skeleton = _outside_strings(text)
    depth = deepest = 0
    for char in skeleton:
        if char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in "]}":
            depth -= 1
    if deepest > MAX_DEPTH:
        raise ScenarioError(
            f"{source}: nests arrays or tables {deepest} deep; at most {MAX_DEPTH} are read"
        )
    if any(part.count(".") >= MAX_KEY_PARTS for part in _NOT_KEY.split(skeleton)):
        raise ScenarioError(f"{source}: has a dotted key of more than {MAX_KEY_PARTS} parts")


def _depth(value: Any) -> int:
    """Nesting depth of parsed tables and arrays (iterative, so it cannot recurse away)."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, level = stack.pop()
        deepest = max(deepest, level)
        children = (
            item.values() if isinstance(item, dict) else item if isinstance(item, list) else ()
        )
        stack.extend((child, level + 1) for child in children)
    return deepest


def read_toml(source: Path) -> dict[str, Any]:
    """Return the parsed TOML of ``source``, read within the limits of this module.

    At most :data:`MAX_BYTES` are read (a device file that never ends is refused), the
    bytes must be UTF-8, and nesting and dotted keys are bounded before the parser runs
    (:data:`MAX_DEPTH`, :data:`MAX_KEY_PARTS`).

    Parameters
    ----------
    source : pathlib.Path
        The file.

    Returns
    -------
    dict
        Its tables.

    Raises
    ------
    ScenarioError
        Naming the file and what is wrong with it.
    """
    try:
        with source.open("rb") as stream:
            raw = stream.read(MAX_BYTES + 1)
    except OSError as error:
        raise ScenarioError(f"{source}: cannot be read: {error.strerror or error}") from None
    if len(raw) > MAX_BYTES:
        raise ScenarioError(
            f"{source}: larger than {MAX_BYTES // 1024} KiB; a scenario or sweep file is a few KiB"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ScenarioError(
            f"{source}: not UTF-8 text (byte 0x{raw[error.start]:02x} at offset {error.start})"
        ) from None
    _check_structure(source, text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{source}: not valid TOML: {error}") from None
    except (RecursionError, MemoryError):
        raise ScenarioError(f"{source}: too deeply nested or too large to read") from None
    if _depth(data) > MAX_DEPTH:
        raise ScenarioError(f"{source}: nests tables more than {MAX_DEPTH} deep")
    return data


class Table:
    """A TOML table being read, with the dotted path of its fields for messages."""

    def __init__(self, data: Any, path: str, source: Path) -> None:
        self.source = source
        self.path = path
        if not isinstance(data, dict):
            self.fail(path or "top level", "a table", data)
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def where(self, key: str) -> str:
        """Return the dotted path of ``key`` in this table."""
        return f"{self.path}.{key}" if self.path else key

    def fail(self, where: str, expected: str, got: Any) -> None:
        """Raise the :class:`ScenarioError` of field ``where``: what was expected, what came."""
        raise ScenarioError(f"{self.source}: field '{where}': expected {expected}, got {got!r}")

    def has(self, key: str) -> bool:
        """Whether the table has ``key``."""
        return key in self.data

    def raw(self, key: str, default: Any = ..., expected: str = "a value") -> Any:
        """Return the value of ``key`` as parsed (``default`` if absent; missing is an error).

        Marks the key as read, for :meth:`finish`.
        """
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise ScenarioError(
                    f"{self.source}: field '{self.where(key)}' is missing: expected {expected}"
                )
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: Any = ...,
        *,
        minimum: float | None = None,
        strict: bool = False,
        maximum: float | None = None,
    ) -> Any:
        """Return ``key`` as a finite float within the bounds (None passes through).

        Without a ``maximum`` the number is still at most ``LARGEST`` in magnitude.
        """
        bounds = ""
        if minimum is not None:
            bounds = f" {'>' if strict else '>='} {minimum:g}"
        if maximum is not None:
            bounds += f" and <= {maximum:g}"
        else:
            bounds += f" within ±{LARGEST:g}"
            maximum = LARGEST
            if minimum is None:
                minimum = -LARGEST
        expected = f"a finite number{bounds}"
        value = self.raw(key, default, expected)
        if value is None:
            return None
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            self.fail(self.where(key), expected, value)
        if minimum is not None and (value <= minimum if strict else value < minimum):
            self.fail(self.where(key), expected, value)
        if maximum is not None and value > maximum:
            self.fail(self.where(key), expected, value)
        return float(value)

    def bounded_fields(self, kind: type) -> dict[str, float]:
        """Read the fields of dataclass ``kind`` that this table gives, in their declared ranges.

        The ranges are the fields' own (:func:`safeteleop.validation.bounded`), so the file
        is checked against exactly what the object accepts.
        """
        values = {}
        for spec in dataclasses.fields(kind):
            bounds = spec.metadata
            if "minimum" in bounds and self.has(spec.name):
                values[spec.name] = self.number(
                    spec.name,
                    minimum=bounds["minimum"],
                    strict=bool(bounds["strict"]),
                    maximum=bounds["maximum"],
                )
        return values

    def boolean(self, key: str, default: Any = ...) -> bool:
        """Return ``key`` as true or false."""
        value = self.raw(key, default, "true or false")
        if not isinstance(value, bool):
            self.fail(self.where(key), "true or false", value)
        return value

    def string(self, key: str, default: Any = ..., choices: Sequence[str] | None = None) -> str:
        """Return ``key`` as a string (one of ``choices`` if given)."""
        expected = f"one of {list(choices)}" if choices else "a string"
        value = self.raw(key, default, expected)
        if not isinstance(value, str) or (choices is not None and value not in choices):
            self.fail(self.where(key), expected, value)
        return str(value)

    def vector(self, key: str, dim: int | None = None, default: Any = ...) -> np.ndarray:
        """Return ``key`` as a non-empty list of finite numbers (of length ``dim`` if given)."""
        expected = (
            f"a list of {dim} finite numbers" if dim else "a list of finite numbers"
        ) + f" within ±{LARGEST:g}"
        value = self.raw(key, default, expected)
        if (
            not isinstance(value, list)
            or not value
            or (dim is not None and len(value) != dim)
            or not all(
                isinstance(x, int | float) and not isinstance(x, bool) and abs(x) <= LARGEST
                for x in value
            )
        ):
            self.fail(self.where(key), expected, value)
        return np.array(value, dtype=float)

    def matrix(self, key: str, columns: int, rows: int | None = None) -> np.ndarray:
        """Return ``key`` as a list of ``rows`` lists of ``columns`` finite numbers."""
        expected = (
            f"a list of {rows if rows else 'n'} lists of {columns} finite numbers "
            f"within ±{LARGEST:g}"
        )
        value = self.raw(key, ..., expected)
        if (
            not isinstance(value, list)
            or (rows is not None and len(value) != rows)
            or not all(
                isinstance(row, list)
                and len(row) == columns
                and all(
                    isinstance(x, int | float) and not isinstance(x, bool) and abs(x) <= LARGEST
                    for x in row
                )
                for row in value
            )
        ):
            self.fail(self.where(key), expected, value)
        return np.array(value, dtype=float)

    def table(self, key: str, optional: bool = False) -> Table | None:
        """Return the sub-table ``key`` (None when ``optional`` and absent)."""
        if optional and key not in self.data:
            self.used.add(key)
            return None
        return Table(self.raw(key, ..., "a table"), self.where(key), self.source)

    def tables(self, key: str) -> list[Table]:
        """Return the non-empty array of tables ``key``."""
        value = self.raw(key, ..., "an array of tables")
        if not isinstance(value, list) or not value:
            self.fail(self.where(key), "a non-empty array of tables", value)
        return [Table(item, f"{self.where(key)}[{i}]", self.source) for i, item in enumerate(value)]

    def read(self, key: Key, dim: int | None = None) -> Any:
        """Return the value of ``key``: its type, default and range are the schema's.

        Parameters
        ----------
        key : Key
            The key (:mod:`safeteleop.config.schema`).
        dim : int, optional
            The length of a vector whose key does not fix it (the scenario's dimension).

        Returns
        -------
        Any
            The value (a float, an int, a string, a bool, an array or a list), or the
            key's default when it is absent.
        """
        kind, default = key.kind, key.default
        if default is None and not self.has(key.name):  # optional, with no value
            self.used.add(key.name)
            return None
        if kind == "number":
            return self.number(key.name, default, **key.bounds)
        if kind == "whole":
            value = self.number(key.name, default, **key.bounds)
            if value is not None and value != int(value):
                self.fail(self.where(key.name), "a whole number", self.data[key.name])
            return None if value is None else int(value)
        if kind == "string":
            return self.string(key.name, default, key.choices)
        if kind == "boolean":
            return self.boolean(key.name, default)
        if kind == "vector":
            return self.vector(key.name, key.length or dim, default)
        if kind == "list":
            value = self.raw(key.name, default, f"a list of {list(key.choices or ())}")
            if (
                not isinstance(value, list)
                or not value
                or any(item not in (key.choices or ()) for item in value)
            ):
                self.fail(
                    self.where(key.name), f"a non-empty list of {list(key.choices or ())}", value
                )
            return value
        raise ValueError(f"key {key.name!r}: no reader for kind {kind!r}")

    def finish(self) -> None:
        """Refuse every field of the table that was not read (a misspelt or unknown key)."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ScenarioError(
                f"{self.source}: unknown field(s) {', '.join(self.where(k) for k in unknown)}"
            )


def checked(table: Table, where: str, build: Any) -> Any:
    """Run a constructor, reporting its ValueError against the field ``where``.

    Parameters
    ----------
    table : Table
        The table being read (for the file name).
    where : str
        The field's dotted path.
    build : callable
        What to run.

    Returns
    -------
    Any
        What ``build`` returned.
    """
    try:
        return build()
    except ScenarioError:
        raise
    except ValueError as error:
        raise ScenarioError(f"{table.source}: field '{where}': {error}") from None
