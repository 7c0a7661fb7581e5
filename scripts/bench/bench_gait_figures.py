"""Cost of the gait-quality figures in the population path (nao_cpg_env.bench.gait_figures)."""

import sys

from nao_cpg_env.bench.gait_figures import main

sys.exit(main())
