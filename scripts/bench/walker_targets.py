"""A shipped walker against candidates on the whole default robustness set and every walker target
(nao_cpg_env.bench.walker_choice)."""

import sys

from nao_cpg_env.bench.walker_choice import main

sys.exit(main())
