"""``python -m facemap_core.cli``: the same as the ``facemap`` command."""

import sys

from .main import main

sys.exit(main())
