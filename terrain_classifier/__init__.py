"""Terrain classification for legged robots (DyRET), after Ahmadi et al., RA-L 2021."""

from typing import Any


def __getattr__(name: str) -> Any:
    """``__version__``, read from the install's metadata when first asked for (importlib.metadata
    costs the node 35 ms of start-up that it never uses)."""
    if name != "__version__":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:  # the one version is package.xml's; setup.py gives it to the install's metadata
        return version("terrain_classifier")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"
