"""``python -m terrain_classifier.cli``: the ``terrain`` command."""

import sys

from . import main

sys.exit(main())
