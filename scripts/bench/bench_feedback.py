"""Open loop against each feedback kind and all together on the robustness conditions (nao_cpg_env.bench.feedback)."""

import sys

from nao_cpg_env.bench.feedback import main

sys.exit(main())
