"""``python -m jaxnodule``: the same as the ``jaxnodule`` console script."""

import sys

from .cli import main

sys.exit(main())
