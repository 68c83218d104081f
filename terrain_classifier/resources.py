"""Where the package's shipped files (config/, models/) are: a source checkout or an install's share dir."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

PACKAGE = "terrain_classifier"
DEFAULT_MODEL_NAME = "dyret_gru.safetensors"


def share_dirs() -> list[Path]:
    here = Path(__file__).resolve().parent
    dirs = [here.parent]  # source checkout (or develop install)
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        with contextlib.suppress(PackageNotFoundError, OSError, ValueError):
            dirs.append(Path(get_package_share_directory(PACKAGE)))
    except ImportError:
        pass
    dirs.append(Path(sys.prefix) / "share" / PACKAGE)  # pip install of the data_files
    return dirs


def find_shared(relative: str) -> Path | None:
    for d in share_dirs():
        p = d / relative
        if p.exists():
            return p
    return None


def default_model_path() -> Path | None:
    return find_shared(f"models/{DEFAULT_MODEL_NAME}")
