"""Benchmark the controller seam inside the batched physics (nao_cpg_env.bench.closed_loop)."""

import sys

from nao_cpg_env.bench.closed_loop import main

sys.exit(main())
