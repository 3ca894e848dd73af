"""``python -m jaxnodule.cli``: the same as the ``jaxnodule`` console script."""

import sys

from . import main

sys.exit(main())
