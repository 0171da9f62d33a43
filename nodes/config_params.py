"""Frozen config dataclasses <-> flat, dotted ROS parameter names (no rclpy here).

A nested config such as FollowerConfig becomes parameters named after its fields:
top-level scalars keep their name (`velocity`), nested dataclasses add a dotted
prefix (`pd.kp`, `safety.stopping.time_gain`), which is the nested YAML form of a
params file. Only scalar fields (bool, int, float, str) are exposed. Each
parameter's description is taken from the `Attributes:` section of the owning
dataclass's docstring (with its units).

`rebuild(base, values)` goes the other way through `dataclasses.replace`, so every
value is validated by the library's `__post_init__` (ValueError naming the field).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

SCALARS = (bool, int, float, str)


@dataclass(frozen=True)
class ParamSpec:
    """One exposed parameter.

    Attributes:
        name: dotted parameter name.
        default: default value (bool, int, float or str).
        description: human-readable description with units.
    """

    name: str
    default: Any
    description: str


_ENTRY = re.compile(r"^(\s*)([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*):\s+(.*)$")


def field_descriptions(cls: type) -> dict[str, str]:
    """Field name -> description from a dataclass docstring.

    Any docstring line `name: text` (or `a, b: text`) naming fields starts an entry;
    more-indented lines continue it (Google "Attributes:" style or grouped sections).
    """
    names = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()
    out: dict[str, str] = {}
    current: list[str] = []
    indent = 0
    for line in (cls.__doc__ or "").splitlines():
        this_indent = len(line) - len(line.lstrip())
        m = _ENTRY.match(line)
        if m:
            entry = [n.strip() for n in m.group(2).split(",")]
            if all(n in names for n in entry):
                current, indent = entry, this_indent
                for n in entry:
                    out[n] = m.group(3).strip()
                continue
        if current and line.strip() and this_indent > indent:
            for n in current:
                out[n] = out[n] + " " + line.strip()
        else:
            current = []
    return out


def _is_float_field(f: dataclasses.Field) -> bool:
    t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
    return t.strip() == "float"


def flatten(config: Any, *, prefix: str = "", exclude: Iterable[str] = ()) -> list[ParamSpec]:
    """The scalar fields of a (nested) config dataclass as ParamSpecs, in declaration order.

    `exclude` names dotted parameters or prefixes (e.g. "vehicle") to leave out.
    """
    excluded = tuple(exclude)
    specs: list[ParamSpec] = []
    descriptions = field_descriptions(type(config))
    for f in dataclasses.fields(config):
        name = prefix + f.name
        if any(name == e or name.startswith(e + ".") for e in excluded):
            continue
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            specs.extend(flatten(value, prefix=name + ".", exclude=excluded))
        elif isinstance(value, SCALARS):
            if _is_float_field(f) and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            specs.append(ParamSpec(name, value, descriptions.get(f.name, f.name)))
    return specs


def rebuild(base: Any, values: Mapping[str, Any]) -> Any:
    """A copy of `base` with the dotted `values` applied (validated by the dataclasses).

    Raises:
        ValueError: an unknown name, or a value the library rejects (its message names the field).
    """
    own: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    names = {f.name: f for f in dataclasses.fields(base)}
    for key, value in values.items():
        head, _, rest = key.partition(".")
        if head not in names:
            raise ValueError(f"{type(base).__name__} has no field {head!r}")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            f = names[head]
            if _is_float_field(f) and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            own[head] = value
    for head, sub in nested.items():
        child = getattr(base, head)
        if not dataclasses.is_dataclass(child):
            raise ValueError(f"{type(base).__name__}.{head} is not a nested config")
        own[head] = rebuild(child, sub)
    if not own:
        return base
    try:
        return dataclasses.replace(base, **own)
    except TypeError as exc:  # e.g. a comparison of a wrong type inside __post_init__
        raise ValueError(f"{type(base).__name__}: {exc}") from None
