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
    from .documents import short

    return f"{key} = {short(err['input'])} is not allowed: {err['msg'].lower()}"


def bool_read_as_number(raw: Any, result: Any, key: str = "") -> str | None:
    """The key of the first ``true``/``false`` in ``raw`` that validation read as a number (pydantic
    reads ``true`` as 1 where a number belongs: ``sample_rate_hz: true`` would be 1 Hz), found by
    walking the file's mapping beside the typed object it became; None when there is none."""
    if isinstance(raw, bool):
        return key.lstrip(".") or "value" if type(result) in (int, float) else None
    pairs: list[tuple[str, Any, Any]] = []
    if isinstance(raw, dict):
        for k, v in raw.items():
            if isinstance(result, dict) and k in result:
                pairs.append((f"{key}.{k}", v, result[k]))
            elif not isinstance(result, dict) and isinstance(k, str) and hasattr(result, k):
                pairs.append((f"{key}.{k}", v, getattr(result, k)))
    elif isinstance(raw, (list, tuple)) and isinstance(result, (list, tuple)) and len(raw) == len(result):
        pairs = [(f"{key}[{i}]", v, r) for i, (v, r) in enumerate(zip(raw, result))]
    for k, v, r in pairs:
        found = bool_read_as_number(v, r, k)
        if found:
            return found
    return None


def refuse_bool_as_number(raw: Any, result: Any, prefix: str = "") -> None:
    """SchemaError where :func:`bool_read_as_number` finds one."""
    found = bool_read_as_number(raw, result, prefix)
    if found:
        raise SchemaError(f"{found} = true/false is not allowed: a number belongs here")


def validated(kind: type[T], data: Any, prefix: str = "", strict: bool = False) -> T:
    """``data`` as a ``kind``, every field checked against its type and bounds (SchemaError).

    ``strict`` (a model file's metadata, which the package itself wrote as JSON): no conversion, so a
    number given as text or a list where a number belongs is refused rather than read."""
    from pydantic import ValidationError

    try:
        if strict:
            text = json.dumps(data, allow_nan=False)
            return _adapter(kind).validate_json(text, strict=True)
        value = _adapter(kind).validate_python(data)
        refuse_bool_as_number(data, value, prefix)
        return value
    except ValidationError as e:
        raise SchemaError(validation_line(e, prefix)) from None
    except (TypeError, ValueError) as e:  # not JSON: a NaN, an object of another kind
        raise SchemaError(f"{prefix or 'value'}: {e}") from None


# the pydantic settings of every typed model a file is read into: an unknown key is refused (a typo
# must not leave a default in force without a word), and so are NaN and infinities (bounds such as
# Gt(0) let an infinity through)
CHECKED: Any = {"extra": "forbid", "allow_inf_nan": False}
