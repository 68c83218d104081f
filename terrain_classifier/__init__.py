"""Terrain classification for legged robots (DyRET), after Ahmadi et al., RA-L 2021."""

from importlib.metadata import PackageNotFoundError, version

try:  # the one version is package.xml's; setup.py gives it to the install's metadata
    __version__ = version("terrain_classifier")
except PackageNotFoundError:  # run from a source tree that was never installed
    __version__ = "unknown"
