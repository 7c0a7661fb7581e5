"""Benchmark the environments' step and population rates (nao_cpg_env.bench.env)."""

import sys

from nao_cpg_env.bench.env import main

sys.exit(main())
