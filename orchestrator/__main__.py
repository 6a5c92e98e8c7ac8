"""``python -m orchestrator``: the ``frictwin`` command line."""

import sys

from orchestrator.cli import main

sys.exit(main())
