"""Step responses of the position servos (nao_cpg_env.devtools.step_response)."""

import sys

from nao_cpg_env.devtools.step_response import main

sys.exit(main())
