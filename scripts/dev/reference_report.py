"""Report on the shipped reference gaits: ranges, harmonics, open-loop playback (nao_cpg_env.devtools.reference_report)."""

import sys

from nao_cpg_env.devtools.reference_report import main

sys.exit(main())
