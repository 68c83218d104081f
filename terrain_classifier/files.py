"""Writing files safely: every file the tools write (models, predictors, JSON, labels.yaml, figures)
appears whole or not at all, even when the writer fails or the machine loses power, and never in
place of one of the run's inputs."""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import signal
import tempfile
from collections.abc import Callable, Iterable, Iterator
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


@contextlib.contextmanager
def staged_folder(target: str | Path) -> Iterator[Path]:
    """``with staged_folder(OUT) as stage``: a multi-file output (import, simulate) built in a hidden
    folder beside ``OUT`` and moved into place when the block ends without error, so that a failure or
    Ctrl-C leaves nothing at ``OUT``.

    A new (or empty) ``OUT`` is the stage renamed; into a folder that holds bags already, each new
    folder is moved in, then each file (labels.yaml last: it names what is there), with SIGINT and
    SIGTERM held until the moves are done. The names were checked free before the work began.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent))
    try:
        yield stage
        held = {signal.SIGINT, signal.SIGTERM}
        signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            if target.is_dir() and any(target.iterdir()):
                for child in sorted(stage.iterdir(), key=lambda c: (not c.is_dir(), c.name)):
                    os.replace(child, target / child.name)
            else:
                os.replace(stage, target)  # onto an empty folder, too
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, held)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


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


def link_loop(path: str | Path) -> bool:
    """Whether ``path`` runs through a loop of symbolic links, itself or a folder on it (every open of
    it fails with ELOOP, which reads as 'no such file' where only existence is asked)."""
    try:
        Path(path).resolve(strict=True)
    except RuntimeError:  # pathlib's 'Symlink loop'
        return True
    except OSError as e:
        return e.errno == errno.ELOOP
    return False


def overwrite_problem(outputs: dict[str, str | Path], inputs: Iterable[str | Path]) -> str | None:
    """Why a run would write over one of its own inputs, or None.

    An output (named by its option in ``outputs``) may not be an input of the run, nor lie inside one
    (a bag folder, a data folder, the folder of a recording), compared as real paths: through
    symbolic links, ``..`` and relative paths alike. A field recording is the one thing a user cannot
    make again, so this is checked before anything is read or written.
    """
    given = [(str(p), Path(os.path.realpath(p))) for p in inputs]
    for option, out in outputs.items():
        real = Path(os.path.realpath(out))
        for name, source in given:
            if real == source:
                return f"{option} '{out}' is the input '{name}': write to another path (nothing was written)"
            if source in real.parents:
                return f"{option} '{out}' lies inside the input '{name}': write outside it (nothing was written)"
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
