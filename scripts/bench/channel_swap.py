"""A genome's walk with CPG channels swapped for the reference's (nao_cpg_env.bench.channel_swap)."""

import sys

from nao_cpg_env.bench.channel_swap import main

sys.exit(main())
