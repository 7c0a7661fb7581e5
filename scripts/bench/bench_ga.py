"""Benchmark one GA stage: evaluations per second, serial and parallel (optimizers.bench.ga)."""

import sys

from optimizers.bench.ga import main

sys.exit(main())
