"""The configuration files' schema: every section and key, its type, range and meaning, once.

A scenario file (:data:`SCENARIO`) and a sweep file (:data:`SWEEP`) are sections of keys.
The parsers (:mod:`.scenario`, :mod:`.sweep`) read each value through the key declared
here (:meth:`~safeteleop.config.toml.Table.read`), so its type, default and range are
written once; the documentation's configuration reference is generated from this module.
A section whose keys are a dataclass's fields (the device, the operator, the watchdogs)
names that dataclass, whose fields carry their own ranges; a section of force laws takes
the laws' parameters from :mod:`safeteleop.law.laws`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from safeteleop.law.cbf.filter import DEFAULT_K
from safeteleop.law.laws import METHODS
from safeteleop.law.limits import LARGEST
from safeteleop.loop.channel import DISTRIBUTIONS
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.faults import FaultPolicy
from safeteleop.loop.operator import OperatorModel
from safeteleop.loop.population import PROFILES

#: The default of a key that must be given.
REQUIRED: Any = ...


@dataclass(frozen=True)
class Key:
    """One key of a section: its type, default, range and meaning.

    Parameters
    ----------
    name : str
        The key as written in the file.
    kind : str
        ``"number"``, ``"whole"`` (a whole number), ``"string"``, ``"boolean"``,
        ``"vector"`` (a list of numbers), ``"matrix"`` (a list of lists), ``"list"`` (a
        list of ``choices``), ``"table"`` or ``"tables"`` (an array of tables).
    doc : str
        What it is, with its unit.
    default : Any
        Its value when absent (:data:`REQUIRED`: it must be given; None: absent means the
        rule ``doc`` states).
    minimum, maximum : float, optional
        The range of a number (``minimum`` excluded when ``strict``); without a
        ``maximum`` a number is at most :data:`~safeteleop.law.limits.LARGEST` in
        magnitude.
    strict : bool
        Whether ``minimum`` itself is excluded.
    choices : tuple of str, optional
        The values a string or a list may take.
    length : int, optional
        The length of a vector (None: the scenario's dimension or any, as ``doc`` says).
    """

    name: str
    kind: str
    doc: str
    default: Any = REQUIRED
    minimum: float | None = None
    maximum: float | None = None
    strict: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None

    @property
    def bounds(self) -> dict[str, Any]:
        """The keyword arguments of :meth:`~safeteleop.config.toml.Table.number`."""
        return {"minimum": self.minimum, "strict": self.strict, "maximum": self.maximum}

    @property
    def required(self) -> bool:
        """Whether the key must be given."""
        return self.default is REQUIRED


@dataclass(frozen=True)
class Section:
    """A table of a file (or an array of tables), and its keys.

    Parameters
    ----------
    path : str
        Its dotted path in the file (``""``: the top level).
    doc : str
        What it holds.
    keys : tuple of Key
        Its own keys.
    many : bool
        An array of tables (``[[path]]``).
    optional : bool
        Whether it may be left out.
    fields_of : type, optional
        A dataclass whose range-carrying fields are keys of the section as well (their
        ranges and defaults the dataclass's own).
    laws : bool
        Whether each table names a force law and its parameters (``method`` and the
        parameters of :mod:`safeteleop.law.laws`; in a sweep each may be a list).
    variants : tuple of (str, tuple of Key), optional
        Keys that depend on the table's ``type`` (a barrier's shape).
    """

    path: str
    doc: str
    keys: tuple[Key, ...] = ()
    many: bool = False
    optional: bool = False
    fields_of: type | None = None
    laws: bool = False
    variants: tuple[tuple[str, tuple[Key, ...]], ...] = ()

    def __getitem__(self, name: str) -> Key:
        for key in self.keys:
            if key.name == name:
                return key
        for _, keys in self.variants:
            for key in keys:
                if key.name == name:
                    return key
        raise KeyError(f"{self.path or 'the top level'} has no key {name!r}")


#: The shapes of an obstacle and the keys of each.
BARRIER_SHAPES: tuple[tuple[str, tuple[Key, ...]], ...] = (
    (
        "half_space",
        (
            Key(
                "normal",
                "vector",
                "the outward normal of the safe side, h = normalᵀp + offset "
                "(normalised: h is the signed distance; not shorter than 1e-9)",
            ),
            Key("offset", "number", "the offset of h = normalᵀp + offset, m"),
        ),
    ),
    (
        "sphere",
        (
            Key("center", "vector", "the centre, m"),
            Key("radius", "number", "the radius, m", minimum=0.0, strict=True),
        ),
    ),
    (
        "vertical_cylinder",
        (
            Key("center_xy", "vector", "the axis' (x, y), m", length=2),
            Key("radius", "number", "the radius, m", minimum=0.0, strict=True),
        ),
    ),
)
_BARRIERS = Section(
    "barriers",
    "One table per obstacle; h ≥ 0 is safe (grown by the airframe's radius).",
    (Key("type", "string", "the shape", choices=tuple(name for name, _ in BARRIER_SHAPES)),),
    many=True,
    variants=BARRIER_SHAPES,
)

_CHANNEL_KEYS = (
    Key("delay_s", "number", "mean one-way delay, s", 0.0, minimum=0.0, maximum=60.0),
    Key("jitter_s", "number", "delay spread, s", 0.0, minimum=0.0, maximum=60.0),
    Key("distribution", "string", "the delay's distribution", "uniform", choices=DISTRIBUTIONS),
    Key("loss", "number", "packet loss rate", 0.0, minimum=0.0, maximum=0.99),
    Key(
        "burst",
        "number",
        "mean length of a burst of losses, packets (0: independent)",
        0.0,
        minimum=0.0,
        maximum=LARGEST,
    ),
    Key("duplicate", "number", "duplication rate", 0.0, minimum=0.0, maximum=1.0),
    Key("reorder", "number", "reordering rate", 0.0, minimum=0.0, maximum=1.0),
    Key("seed", "whole", "seed of the packet fates", 0, minimum=0.0, maximum=2.0**63 - 1),
)

#: The sections of a scenario file, in the order a file gives them.
SCENARIO: tuple[Section, ...] = (
    Section(
        "",
        "The experiment.",
        (
            Key("name", "string", "its name"),
            Key("description", "string", "what it is", ""),
            Key(
                "dt",
                "number",
                "control period (the paper's Δt), s",
                minimum=0.0,
                strict=True,
                maximum=1.0,
            ),
            Key("duration", "number", "flight time, s", minimum=0.0, strict=True, maximum=3600.0),
            Key(
                "K",
                "vector",
                "CBF gains (k0, k1) of s² + k1·s + k0, both > 0 (Hurwitz)",
                list(DEFAULT_K),
                length=2,
            ),
            Key(
                "energy_rates",
                "list",
                "every law with an energy rate is flown with each",
                ["paper", "sampled"],
                choices=("paper", "sampled"),
            ),
            Key(
                "authorities",
                "list",
                "every condition is flown under each (distinct)",
                ["operator"],
                choices=("operator", "shared"),
            ),
            Key(
                "vehicle_radius",
                "number",
                "the airframe's radius, by which every barrier is "
                "grown (default: the plant's own, 0 for the double integrator, the rotor tips "
                "for MuJoCo), m",
                None,
                minimum=0.0,
                maximum=100.0,
            ),
        ),
    ),
    Section(
        "start",
        "The UAV's start, strictly inside the safe set.",
        (
            Key("position", "vector", "position, m (2 or 3 coordinates: the dimension m)"),
            Key("velocity", "vector", "velocity, m/s (default zero)", None),
        ),
    ),
    _BARRIERS,
    Section(
        "device",
        "The haptic device (default: a 3D Systems Touch).",
        (
            Key(
                "force_rate_n_per_s",
                "number",
                "the output stage's force-rate limit, N/s",
                DeviceProfile.force_rate_n_per_s,
                minimum=0.0,
                strict=True,
            ),
            Key(
                "workspace_half_m",
                "vector",
                "the stylus workspace's half-extents, m (at least m)",
                list(DeviceProfile.workspace_half_m),
            ),
        ),
        optional=True,
        fields_of=DeviceProfile,
    ),
    Section(
        "operator",
        "The simulated person: passive hand and voluntary reaction.",
        optional=True,
        fields_of=OperatorModel,
    ),
    Section(
        "plan",
        "The person's intention: keyframes joined smoothly.",
        (
            Key("times", "vector", "keyframe times, s (increasing, from 0)"),
            Key(
                "velocity",
                "matrix",
                "the commanded velocity at each time, m/s (or displacement_m)",
                None,
            ),
            Key(
                "displacement_m",
                "matrix",
                "the stylus displacement at each time, m (or velocity)",
                None,
            ),
        ),
    ),
    Section(
        "conditions",
        "One table per force law to fly.",
        (Key("label", "string", "its name in tables and files (default: the law's label)", None),),
        many=True,
        laws=True,
    ),
    Section(
        "shadow",
        "The shadow flight renders this condition; every condition is evaluated on it.",
        (Key("render", "string", "a condition's label (default: the first)", None),),
        optional=True,
    ),
    Section(
        "disturbance",
        "A wind gust on the plant.",
        (
            Key("type", "string", "the disturbance", choices=("gust",)),
            Key("start_s", "number", "its start, s", minimum=0.0),
            Key("duration_s", "number", "its length, s", minimum=0.0, strict=True),
            Key("acceleration", "vector", "its acceleration, m/s²"),
        ),
        optional=True,
    ),
    Section(
        "channel",
        "The network between the station and the UAV (default: ideal).",
        _CHANNEL_KEYS,
        optional=True,
    ),
    Section(
        "faults",
        "The watchdogs' timeouts and re-arming.",
        (
            Key(
                "rearm",
                "boolean",
                "whether the loop waits for a re-arm after a fault",
                FaultPolicy.rearm,
            ),
        ),
        optional=True,
        fields_of=FaultPolicy,
    ),
)

#: The operator fields a sweep's population may range over.
RANGE_KEYS = (
    "mass_kg",
    "damping_ns_per_m",
    "stiffness_n_per_m",
    "reaction_gain_m_per_n",
    "reaction_delay_s",
    "force_scale",
)

#: The sections of a sweep file.
SWEEP: tuple[Section, ...] = (
    Section(
        "",
        "The study.",
        (
            Key("name", "string", "its name"),
            Key(
                "scenario",
                "string",
                "the base scenario (obstacles, start, dt, K, device): a "
                "shipped name or a file beside the sweep",
                "paper_wall",
            ),
            Key(
                "duration",
                "number",
                "flight time of every closed loop, s (default: the scenario's)",
                None,
                minimum=0.0,
                strict=True,
                maximum=3600.0,
            ),
            Key(
                "seed",
                "whole",
                "seed of the population and the packet fates",
                0,
                minimum=0.0,
                maximum=2.0**32 - 1,
            ),
            Key("chunk", "whole", "closed loops per task", 2000, minimum=1.0),
            Key(
                "dt",
                "number",
                "control period(s), s: a value or a list, crossed (default: the scenario's)",
                None,
                minimum=0.0,
                strict=True,
                maximum=1.0,
            ),
        ),
    ),
    Section(
        "population",
        "Random operators, the same for every law (paired).",
        (
            Key("size", "whole", "operators per (scene, profile, law)", minimum=1.0, maximum=1e7),
            Key("profiles", "list", "intention profiles", list(PROFILES), choices=PROFILES),
            *(
                Key(
                    name,
                    "vector",
                    f"[low, high] of the operators' {name} (within [operator]'s range)",
                    None,
                    length=2,
                )
                for name in RANGE_KEYS
            ),
        ),
    ),
    Section(
        "methods",
        "One table per force law; each parameter a value or a list (lists crossed).",
        many=True,
        laws=True,
    ),
    Section(
        "scenes",
        "More obstacles to fly the same operators among.",
        (
            Key("name", "string", "the scene's name"),
            Key("barriers", "tables", "its obstacles, as a scenario's [[barriers]]"),
        ),
        many=True,
        optional=True,
    ),
    Section(
        "channel",
        "Network variants: each key a value or a list (lists crossed).",
        _CHANNEL_KEYS,
        optional=True,
    ),
    Section(
        "probe",
        "Every run flown twice, once pushed on the stylus: a half-sine away "
        "from the first obstacle.",
        (
            Key("start_s", "number", "the push's start, s", 14.0, minimum=0.0, maximum=3600.0),
            Key(
                "duration_s", "number", "its length, s", 0.3, minimum=0.0, strict=True, maximum=60.0
            ),
            Key("force_n", "number", "its peak, N", 0.5, minimum=0.0, strict=True, maximum=100.0),
            Key(
                "window_s",
                "number",
                "the windows the response's envelope is measured over (four must fit after "
                "the push), s",
                2.0,
                minimum=0.0,
                strict=True,
                maximum=60.0,
            ),
        ),
        optional=True,
    ),
)


def section(sections: tuple[Section, ...], path: str) -> Section:
    """Return the section of ``sections`` at ``path``.

    Parameters
    ----------
    sections : tuple of Section
        :data:`SCENARIO` or :data:`SWEEP`.
    path : str
        Its dotted path (``""``: the top level).

    Returns
    -------
    Section
        The section.
    """
    for candidate in sections:
        if candidate.path == path:
            return candidate
    raise KeyError(f"no section {path!r}")


#: The methods a ``[[conditions]]`` or ``[[methods]]`` table may name.
LAW_METHODS = METHODS
