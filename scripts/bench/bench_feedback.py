"""Open loop against each feedback kind, all together and residual policies on the robustness conditions
(nao_cpg_env.bench.feedback)."""

import sys

from nao_cpg_env.bench.feedback import main


def load_residual(ref: str):
    """A residual policy (``model.zip`` or ``shipped``) as the benchmark's controller (needs the rl extra)."""
    from pathlib import Path

    from optimizers.rl import load_policy, residual_spec, shipped_residual_model

    return residual_spec(load_policy(shipped_residual_model("straight") if ref == "shipped" else Path(ref)))


sys.exit(main(residual_loader=load_residual))
