"""Sagittal push margin: the impulse against the feet, the posture, a capture step (nao_cpg_env.bench.push_margin)."""

import sys

from nao_cpg_env.bench.push_margin import main

sys.exit(main())
