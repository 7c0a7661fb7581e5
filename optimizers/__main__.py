"""``python -m optimizers``: the same entry point as the ``nao-cpg`` command."""

import sys

from optimizers.commands import main

sys.exit(main())
