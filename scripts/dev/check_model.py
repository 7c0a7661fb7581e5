"""Check the NAO model: sole heights, foot clearance, holding the stand (nao_cpg_env.devtools.check_model)."""

import sys

from nao_cpg_env.devtools.check_model import main

sys.exit(main())
