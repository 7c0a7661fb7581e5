"""nao-cpg: Matsuoka CPG walking of the NAO humanoid in MuJoCo."""

__version__ = "0.1.0"

from nao_cpg_env.registration import register_envs as _register_envs

_register_envs()


from nao_cpg_env.paths import asset_path

__all__ = ["__version__", "asset_path", "evaluate_population", "evaluator_for"]


def __getattr__(name: str):
    # lazy: the population evaluator pulls in MuJoCo and the CPG, which `import nao_cpg_env` need not
    if name in ("evaluate_population", "evaluator_for"):
        from nao_cpg_env import population

        return getattr(population, name)
    raise AttributeError(f"module 'nao_cpg_env' has no attribute {name!r}")
