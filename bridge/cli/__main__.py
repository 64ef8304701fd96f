"""``python -m bridge.cli``: the ``swarmcity`` command."""

import sys

from bridge.cli import main

sys.exit(main())
