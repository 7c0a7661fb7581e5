"""How far the default CPG integration is from the Matsuoka ODE (nao_cpg_env.bench.integration): prints and writes results/integration_accuracy.json."""

import sys

from nao_cpg_env.bench.integration import main

sys.exit(main())
