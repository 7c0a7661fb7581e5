"""The circular walk's path figure cut at every phase, and averaged (nao_cpg_env.bench.path_figure)."""

import sys

from nao_cpg_env.bench.path_figure import main

sys.exit(main())
