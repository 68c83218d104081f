"""``python -m terrain_classifier.cli``: the ``terrain`` command (its signal handler first)."""

from ..entry import terrain

terrain()
