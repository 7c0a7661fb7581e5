"""(Re)write assets/nao/nao.xml from the facts in assets/nao/ (nao_cpg_env.model_builder); --check: exit 1 if stale."""

import sys

from nao_cpg_env.model_builder import main

sys.exit(main())
