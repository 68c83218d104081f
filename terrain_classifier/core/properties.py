"""Terrain properties: the quantities a gait controller acts on (a friction coefficient, a ground
stiffness, a speed limit), per terrain, from a YAML table; and the estimate's value of each, the
terrains' values weighted by the filter's belief, so a controller reads mu rather than a name.

The table (``properties_path`` of the node, ``terrain replay --properties``)::

    terrains:
      concrete: {friction: 0.9, speed_limit: 0.5}
      grass:    {friction: 0.6, speed_limit: 0.4}
      unknown:  {friction: 0.3, speed_limit: 0.2}   # the conservative entry

Every class of the model has a row, and so does ``unknown``: the conservative values, given while the
estimate is unknown (a terrain the novelty check does not know, or before the first step) and
weighted by the belief in the filter's unknown state otherwise. Every row names the same properties;
values are finite numbers (``true`` is not one), and those no terrain can have below zero (NON_NEGATIVE:
a friction coefficient, a stiffness, a speed limit) are at least 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from annotated_types import Ge, Le

from .documents import DocumentError, read_yaml
from .estimate import UNKNOWN
from .names import Name
from .schema import CHECKED, SchemaError, validated

MAX_PROPERTIES = 64
NON_NEGATIVE = ("friction", "stiffness", "speed_limit")
Value = Annotated[float, Ge(-1e12), Le(1e12)]


@dataclass(frozen=True)
class _TableFile:
    __pydantic_config__ = CHECKED

    terrains: dict[Name, dict[Name, Value]]


@dataclass(frozen=True)
class PropertyTable:
    """Property names and each terrain's values (``unknown`` among them) in that order."""

    names: tuple[str, ...]
    rows: dict[str, tuple[float, ...]]
    source: str = "the property table"  # the file it was read from, for the refusals

    def of(self, states: Sequence[str], belief: Sequence[float], label: str) -> tuple[tuple[str, float], ...]:
        """The estimate's (name, value) pairs: the conservative row while ``label`` is unknown, else
        the rows of ``states`` (the filter's, in its order) weighted by ``belief``."""
        if label == UNKNOWN:
            return tuple(zip(self.names, self.rows[UNKNOWN]))
        total = [0.0] * len(self.names)
        for state, b in zip(states, belief):
            for i, v in enumerate(self.rows[state]):
                total[i] += b * v
        return tuple(zip(self.names, total))

    def check_classes(self, classes: Sequence[str]) -> None:
        """Refuse a table that lacks a row for one of a model's classes."""
        missing = [c for c in classes if c not in self.rows]
        if missing:
            raise SchemaError(
                f"{self.source} has no row for the model's terrain {missing[0]!r} (terrains.{missing[0]})"
            )


def parse_properties(data: Any, source: str = "the property table") -> PropertyTable:
    try:
        table = validated(_TableFile, data, "")
    except SchemaError as e:
        raise SchemaError(f"{source}: {e}") from None
    rows = table.terrains
    if UNKNOWN not in rows:
        raise SchemaError(
            f"{source}: terrains.{UNKNOWN} is missing: the conservative values for a terrain the model does not know"
        )
    names = tuple(rows[UNKNOWN])
    if not names:
        raise SchemaError(f"{source}: terrains.{UNKNOWN} names no property")
    if len(names) > MAX_PROPERTIES:
        raise SchemaError(f"{source}: {len(names)} properties (at most {MAX_PROPERTIES})")
    for terrain, row in rows.items():
        if set(row) != set(names):
            odd = sorted(set(row) ^ set(names))[0]
            raise SchemaError(
                f"{source}: terrains.{terrain} and terrains.{UNKNOWN} differ in {odd!r}: "
                "every row names the same properties"
            )
    for terrain, row in rows.items():
        negative = next((n for n in NON_NEGATIVE if row.get(n, 0.0) < 0), None)
        if negative:
            raise SchemaError(
                f"{source}: terrains.{terrain}.{negative} = {row[negative]:g}: a {negative} is at least 0"
            )
    return PropertyTable(names, {t: tuple(float(row[n]) for n in names) for t, row in rows.items()}, source)


def load_properties(path: str | Path, classes: Sequence[str] | None = None) -> PropertyTable:
    """The table in ``path`` (SchemaError, OSError, yaml.YAMLError say why not); with ``classes``,
    a row for each is required."""
    path = Path(path)
    try:
        data = read_yaml(path)
    except DocumentError as e:
        raise SchemaError(str(e)) from None
    table = parse_properties(data, str(path))
    if classes is not None:
        table.check_classes(classes)
    return table
