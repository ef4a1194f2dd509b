"""``python -m qpbench``: the same as the ``qpbench`` command."""

import sys

from qpbench.cli.main import main

sys.exit(main())
