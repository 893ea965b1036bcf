"""``python -m swarm_cli`` is the same as ``swarm``."""

import sys

from swarm_cli.main import main

sys.exit(main())
