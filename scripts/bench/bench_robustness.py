"""Time the robustness benchmark's whole default condition set for a controller (nao_cpg_env.bench.robustness)."""

import sys

from nao_cpg_env.bench.robustness import main

sys.exit(main())
