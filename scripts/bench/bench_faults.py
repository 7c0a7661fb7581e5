"""Time to exit after Ctrl-C on compare, peak memory on a long slow reference (optimizers.bench.faults)."""

import sys

from optimizers.bench.faults import main

try:
    sys.exit(main())
except KeyboardInterrupt:
    print("\nbench_faults: interrupted", file=sys.stderr)
    sys.exit(130)
