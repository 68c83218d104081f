"""The one atomic file writer: every file the tools write (models, predictors, JSON, labels.yaml,
figures) appears whole or not at all, even when the writer fails or the machine loses power."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any


def write_atomic(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """Call ``write`` on a temporary file in the target folder, fsync it, then rename it over ``path``.

    On any error the temporary file is removed and ``path`` is left as it was. The file gets the
    permissions of any other new file (umask), not mkstemp's private 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def output_problem(path: str | Path, folder: bool = False) -> str | None:
    """Why ``path`` cannot be written as a file (or, with ``folder``, as a folder), or None.

    Checked before a command does its work, so that a typo or a read-only folder costs a message,
    not an hour of training: a file path must not be a folder (nor a folder a file), and the
    nearest folder on the path that exists must take a new file (probed with a temporary one,
    which also catches read-only and special file systems). Writes nothing that stays.
    """
    path = Path(path)
    if not folder and path.is_dir():
        return f"'{path}' is a folder; give a file path"
    if folder and path.exists() and not path.is_dir():
        return f"'{path}' is a file; give a folder"
    base = path if folder and path.is_dir() else path.parent
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        return f"'{base}' on the path '{path}' is not a folder"
    try:
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as e:
        return f"cannot write in '{base}' ({e.strerror or e})"
    return None


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_atomic(path, lambda f: f.write(text.encode()))


def finite_or_none(data: Any) -> Any:
    """``data`` with every NaN or infinite float (a figure with nothing to measure: the delay of a walk
    without a terrain change) as None, in dicts, lists and tuples: strict JSON has no NaN."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite_or_none(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite_or_none(v) for v in data]
    return data


def write_json(path: str | Path, data: object) -> Path:
    """Strict JSON (NaN and infinities as null: :func:`finite_or_none`), with one-space indents."""
    return write_text_atomic(path, json.dumps(finite_or_none(data), indent=1, allow_nan=False))
