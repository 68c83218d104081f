"""Names that reach a topic, a message or a file name (terrain names, robot names): printable text
of bounded length, in letters, digits and ``_ . + -`` (a space inside), so that one cannot carry a
separator of the command line (``0=grass;3=sand``), a path or a control character onward."""

from __future__ import annotations

import re
from typing import Annotated

from pydantic import AfterValidator

MAX_LENGTH = 64
_NAME = re.compile(r"\w([\w .+-]*[\w.+-])?")


def name_problem(text: object, what: str) -> str | None:
    """Why ``text`` cannot be a ``what`` (None when it can)."""
    if not isinstance(text, str):
        return f"the {what} {text!r} is not text"
    if len(text) > MAX_LENGTH:
        return f"the {what} {text[:20]!r}... is {len(text)} characters long (at most {MAX_LENGTH})"
    if not _NAME.fullmatch(text):
        return (
            f"the {what} {text!r} is not a name: letters, digits and _ . + - (a space inside), "
            "beginning with a letter or digit"
        )
    return None


def _checked(text: str) -> str:
    if problem := name_problem(text, "name"):
        raise ValueError(problem)
    return text


Name = Annotated[str, AfterValidator(_checked)]  # a pydantic field that holds such a name
