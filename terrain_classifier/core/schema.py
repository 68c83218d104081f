"""Typed checks of what a file holds: a mapping read from YAML or a model file's JSON metadata,
validated by the typed models the package runs on (pydantic over its dataclasses), each problem
one line naming the key."""

from __future__ import annotations

import functools
import json
from typing import Any, TypeVar

T = TypeVar("T")


class SchemaError(ValueError):
    """A value that its typed model refuses; the message is one line naming the key."""


@functools.cache
def _adapter(kind: Any) -> Any:
    from pydantic import TypeAdapter

    return TypeAdapter(kind)


def validation_line(e: Any, prefix: str = "") -> str:
    """A pydantic ValidationError as one line: the key (``sources[2].topic``, under ``prefix``), and
    what is wrong with it."""
    err = e.errors(include_url=False)[0]
    key = prefix + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"])
    key = key.lstrip(".")
    if err["type"] == "missing":
        return f"{key} is missing"
    if err["type"] in ("unexpected_keyword_argument", "extra_forbidden"):
        return f"unknown key {key}"
    if err["type"] == "value_error":  # a relation between keys (SegmentationConfig.__post_init__)
        return f"{key}: {err['msg'].removeprefix('Value error, ')}"
    return f"{key} = {err['input']!r} is not allowed: {err['msg'].lower()}"


def validated(kind: type[T], data: Any, prefix: str = "", strict: bool = False) -> T:
    """``data`` as a ``kind``, every field checked against its type and bounds (SchemaError).

    ``strict`` (a model file's metadata, which the package itself wrote as JSON): no conversion, so a
    number given as text or a list where a number belongs is refused rather than read."""
    from pydantic import ValidationError

    try:
        if strict:
            text = json.dumps(data, allow_nan=False)
            return _adapter(kind).validate_json(text, strict=True)
        return _adapter(kind).validate_python(data)
    except ValidationError as e:
        raise SchemaError(validation_line(e, prefix)) from None
    except (TypeError, ValueError) as e:  # not JSON: a NaN, an object of another kind
        raise SchemaError(f"{prefix or 'value'}: {e}") from None


# the pydantic settings of every typed model a file is read into: an unknown key is refused (a typo
# must not leave a default in force without a word), and so are NaN and infinities (bounds such as
# Gt(0) let an infinity through)
CHECKED: Any = {"extra": "forbid", "allow_inf_nan": False}
