"""``python -m fapstream`` runs the ``fapplay`` command line."""

import sys

from .cli import main

sys.exit(main())
