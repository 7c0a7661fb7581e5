"""Benchmark the NAO model's simulation speed against gymnasium's humanoid (nao_cpg_env.bench.model)."""

import sys

from nao_cpg_env.bench.model import main

sys.exit(main())
