"""Benchmark one GA stage: evaluations per second, serial and parallel (optimizers.bench.ga)."""

import sys

from optimizers.bench.ga import main

try:
    sys.exit(main())
except KeyboardInterrupt:
    print("\nbench_ga: interrupted", file=sys.stderr)
    sys.exit(130)
