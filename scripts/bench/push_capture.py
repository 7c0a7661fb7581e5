"""The capture point after each push against the support polygon (nao_cpg_env.bench.push_capture)."""

import sys

from nao_cpg_env.bench.push_capture import main

sys.exit(main())
