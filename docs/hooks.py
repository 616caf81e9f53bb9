"""MkDocs hooks of the safeteleop documentation: generated reference tables, docstring roles.

- ``reference/configuration.md`` carries markers (``<!-- generated: scenario -->``, …)
  that are replaced by tables generated from the code: the scenario and sweep files'
  schema (:mod:`safeteleop.config.schema`), every force law's parameters
  (:mod:`safeteleop.law.laws`) and the feasibility limits (:mod:`safeteleop.law.limits`).
  Nothing there is copied by hand, so it cannot drift from what the parsers accept.
- The docstrings are numpydoc with Sphinx roles (``:func:`~safeteleop.simulate```); the
  API reference shows each role as inline code of the name it points at.
"""

from __future__ import annotations

import dataclasses
import enum
import re
from typing import Any

from numpydoc.docscrape import ClassDoc

#: ``:role:`~a.b.c``` or ``:role:`text <a.b.c>```.
ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|exc|obj|const|term):`([^`]+)`")


def _role_text(match: re.Match[str]) -> str:
    target = match.group(1)
    explicit = re.match(r"(.+?)\s*<(.+)>$", target)
    if explicit:
        return f"`{explicit.group(1).strip()}`"
    if target.startswith("~"):
        return f"`{target[1:].rsplit('.', 1)[-1]}`"
    return f"`{target}`"


def roles_as_code(text: str) -> str:
    """Return ``text`` with every Sphinx role written as inline code."""
    return ROLE.sub(_role_text, text)


def _shown(value: Any) -> str:
    if value is ...:
        return "required"
    if value is None:
        return "—"
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, float):
        return f"`{value:g}`"
    if isinstance(value, str):
        return f'`"{value}"`'
    return f"`{value}`"


def _range(
    minimum: Any,
    maximum: Any,
    strict: bool,
    choices: Any = None,
    kind: str = "number",
    length: Any = None,
) -> str:
    from safeteleop.law.limits import LARGEST

    if choices:
        return "one of " + ", ".join(f'`"{c}"`' for c in choices)
    if kind in ("string", "boolean", "table", "tables"):
        return "—"
    if kind in ("vector", "matrix"):
        size = f"{length} " if length else ""
        return f"{size}finite entries within ±{LARGEST:g}"
    parts = []
    if minimum is not None:
        parts.append(f"{'>' if strict else '≥'} {minimum:g}")
    parts.append(f"≤ {maximum:g}" if maximum is not None else f"within ±{LARGEST:g}")
    whole = "a whole number " if kind == "whole" else ""
    return whole + " and ".join(parts)


def _key_range(key: Any) -> str:
    return _range(key.minimum, key.maximum, key.strict, key.choices, key.kind, key.length)


def _cell(text: str) -> str:
    return roles_as_code(" ".join(str(text).split())).replace("|", "\\|")


def _field_docs(kind: type) -> dict[str, str]:
    """Return the Parameters of a dataclass's numpydoc docstring, by name."""
    docs = {}
    for parameter in ClassDoc(kind, config={"show_class_members": False})["Parameters"]:
        for name in parameter.name.split(","):
            docs[name.strip()] = " ".join(parameter.desc)
    return docs


def _section_table(section: Any) -> list[str]:
    rows = ["| key | type | default | range | meaning |", "|---|---|---|---|---|"]
    keys = list(section.keys)
    for key in keys:
        rows.append(
            f"| `{key.name}` | {key.kind} | {_shown(key.default)} | "
            f"{_key_range(key)} | {_cell(key.doc)} |"
        )
    if section.fields_of is not None:
        docs = _field_docs(section.fields_of)
        own = {key.name for key in keys}
        for spec in dataclasses.fields(section.fields_of):
            if "minimum" not in spec.metadata or spec.name in own:
                continue
            meta = spec.metadata
            rows.append(
                f"| `{spec.name}` | number | {_shown(spec.default)} | "
                f"{_range(meta['minimum'], meta['maximum'], meta['strict'])} | "
                f"{_cell(docs.get(spec.name, ''))} |"
            )
    for shape, shape_keys in section.variants:
        for key in shape_keys:
            rows.append(
                f'| `{key.name}` (`type = "{shape}"`) | {key.kind} | '
                f"{_shown(key.default)} | {_key_range(key)} | {_cell(key.doc)} |"
            )
    if section.laws:
        rows.append("| `method` | string | required | one of the laws below | the force law |")
        rows.append(
            "| *the law's parameters* | | the law's | the law's | see [the laws](#force-laws) |"
        )
    return rows


def _file_tables(sections: Any, title: str) -> str:
    out = []
    for section in sections:
        name = section.path or "top level"
        brackets = f"[[{section.path}]]" if section.many else f"[{section.path}]"
        header = "top level" if not section.path else brackets
        optional = " (optional)" if section.optional else ""
        out += [
            f"### {title}: {header}{optional}" if section.path else f"### {title}: {name}",
            "",
            _cell(section.doc),
            "",
            *_section_table(section),
            "",
        ]
    return "\n".join(out)


def _laws_tables() -> str:
    from safeteleop.law.laws import LAWS

    out = []
    for method, law in LAWS.items():
        doc = (law.__doc__ or "").strip().split("\n\n")[0]
        out += [
            f"### `{method.value}` — `{law.__name__}`",
            "",
            _cell(doc),
            "",
            "| parameter | default | range | meaning |",
            "|---|---|---|---|",
        ]
        for spec in dataclasses.fields(law):
            meta = spec.metadata
            if "choices" in meta:
                limits = _range(None, None, False, [c.value for c in meta["choices"]])
            else:
                limits = _range(meta.get("minimum"), meta.get("maximum"), bool(meta.get("strict")))
                if meta.get("optional"):
                    limits += " (or absent)"
            out.append(
                f"| `{spec.name}` | {_shown(spec.default)} | {limits} | "
                f"{_cell(meta.get('doc', ''))} |"
            )
        out.append("")
    return "\n".join(out)


def _limits_table() -> str:
    from safeteleop.law.limits import LIMITS

    out = ["| limit | quantity | interval | why |", "|---|---|---|---|"]
    for name, limit in LIMITS.items():
        low = "−∞" if limit.minimum is None else f"{limit.minimum:g}"
        high = "∞" if limit.maximum is None else f"{limit.maximum:g}"
        out.append(f"| {name} | `{limit.quantity}` | [{low}, {high}] | {_cell(limit.reason)} |")
    return "\n".join(out) + "\n"


def _generated(which: str) -> str:
    from safeteleop.config.schema import SCENARIO, SWEEP

    if which == "scenario":
        return _file_tables(SCENARIO, "Scenario")
    if which == "sweep":
        return _file_tables(SWEEP, "Sweep")
    if which == "laws":
        return _laws_tables()
    if which == "limits":
        return _limits_table()
    raise ValueError(f"unknown generated table {which!r}")


MARKER = re.compile(r"<!-- generated: (\w+) -->")


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """Replace each ``<!-- generated: NAME -->`` marker by its table."""
    return MARKER.sub(lambda match: _generated(match.group(1)), markdown)


try:  # the API reference's docstrings (mkdocstrings loads this file as a griffe extension)
    import griffe
except ImportError:  # pragma: no cover - only MkDocs with mkdocstrings imports this file
    griffe = None

if griffe is not None:

    class RolesAsCode(griffe.Extension):
        """Write the Sphinx roles of every docstring as inline code of their target."""

        def on_instance(self, *, obj: Any, **kwargs: Any) -> None:
            """Rewrite ``obj``'s docstring (called for every object griffe loads)."""
            if obj.docstring is not None:
                obj.docstring.value = roles_as_code(obj.docstring.value)
