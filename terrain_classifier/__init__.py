"""Terrain classification for legged robots (DyRET), after Ahmadi et al., RA-L 2021."""

__version__ = "0.1.0"
