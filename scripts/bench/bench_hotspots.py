"""Time the environments' hot spots, optionally against a baseline copy (nao_cpg_env.bench.hotspots)."""

import sys

from nao_cpg_env.bench.hotspots import main

sys.exit(main())
