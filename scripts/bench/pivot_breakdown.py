"""Where a circular walk's stance pivot comes from (nao_cpg_env.bench.pivot_breakdown)."""

import sys

from nao_cpg_env.bench.pivot_breakdown import main

sys.exit(main())
