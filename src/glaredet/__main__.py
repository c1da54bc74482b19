"""``python -m glaredet``: the same as the ``glaredet`` command."""

import sys

from glaredet.cli import main

sys.exit(main())
