"""Build the shipped reference gaits assets/reference/*.csv (nao_cpg_env.reference.recipe)."""

import sys

from nao_cpg_env.reference.recipe import main

sys.exit(main())
