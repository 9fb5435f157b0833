"""``python -m lieflow``: the command line of :mod:`lieflow.cli`."""

import sys

from .cli import main

sys.exit(main())
