"""``python -m quadlab``: see :mod:`quadlab.cli`."""

import sys

from .cli import main

sys.exit(main())
