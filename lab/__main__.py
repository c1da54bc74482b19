"""``python -m lab``: the lab's command (:mod:`lab.cli`)."""

import sys

from lab.cli import main

sys.exit(main())
