"""Time to exit after Ctrl-C on compare, peak memory on a long slow reference (optimizers.bench.faults)."""

import sys

from optimizers.bench.faults import main

sys.exit(main())
