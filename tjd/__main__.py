"""``python -m tjd`` is the ``tjd`` command."""

import sys

from .cli import main

sys.exit(main())
