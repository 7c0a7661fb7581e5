"""Genome search on the ``NaoCPG-v0`` reward at equal evaluation budgets.

The fit comparison (:mod:`optimizers.comparison`) scores genomes by trajectory fit alone;
here every optimizer maximises the environment's own reward (MuJoCo walk + fit error,
:class:`optimizers.protocol.WalkObjective`), so RL over the genome can sit beside them:

=============  =====================================================================
any registered  an optimizer of :mod:`optimizers.registry` (``ga``, ``cmaes``, ``random``, ...),
optimizer       with the reward study's settings of :data:`REWARD_SETTINGS`
``ppo``         SB3 PPO on ``NaoCPG-v0``, one genome per env step (``nao-cpg train-genome-rl``)
=============  =====================================================================

Two starts, the same for all: ``fit`` searches around a genome (default the shipped
fit optimum), whose walk is every run's first evaluation — the GA's population is that genome plus bit-flipped copies, CMA-ES's first
mean is it with ``sigma0 = START_SPREAD``, random search samples ``N(it, START_SPREAD)``, PPO
acts in offsets from it with an initial std of ``START_SPREAD`` of each gene's range;
PPO's learning rate is scaled down by as much as its std is;
``scratch`` searches the whole box (uniform population / samples, CMA-ES from a random
point with sigma0 0.25, PPO around the middle of the bounds).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

#: The method of the comparison that is not a registered optimizer: RL over the genome.
PPO: str = "ppo"
PPO_LABEL: str = "PPO over the genome"
STARTS: tuple[str, ...] = ("fit", "scratch")
#: Initial spread around the start genome, as a fraction of each gene's range (sd): the reward is
#: sharp around the shipped genome (docs/rl.md, "RL over the genome", has the measured fall rates).
START_SPREAD: float = 0.005
#: GA population of the reward search (the paper's 200 would leave ~4 generations of a 1000-walk budget).
REWARD_GA_POPULATION: int = 40
#: Settings of the registered optimizers in the reward search, per start (the rest: the optimizer's
#: budget-matched defaults). CMA-ES restarts with IPOP: a flat start (every walk fails) stops pycma
#: at once and would leave the budget unspent.
REWARD_SETTINGS: dict[str, dict[str, dict[str, Any]]] = {
    "fit": {"ga": {"population": REWARD_GA_POPULATION}, "cmaes": {"sigma0": START_SPREAD, "restarts": "ipop"},
            "random": {"batch": 50, "spread": START_SPREAD}},
    "scratch": {"ga": {"population": REWARD_GA_POPULATION}, "cmaes": {"sigma0": 0.25, "restarts": "ipop"},
                "random": {"batch": 50, "spread": START_SPREAD}},
}


def reward_optimizers() -> tuple[str, ...]:
    """The methods of the reward search: every registered optimizer, and PPO."""
    from . import registry

    return registry.names() + (PPO,)


def method_label(name: str) -> str:
    from . import registry

    return PPO_LABEL if name == PPO else registry.label(name)
#: PPO update size (genomes per update = n_steps x n_envs): budgets are best multiples of it.
PPO_N_ENVS: int = 2
#: Figures of a walk kept in a run's result.
WALK_FIGURES: tuple[str, ...] = ("reward", "fit_error", "forward_distance", "lateral_drift", "path_distance",
                                 "yaw_per_step", "energy", "mean_tilt", "fell", "time_to_fall", "failed")


class RecordingObjective:
    """``-reward`` of genomes whose free genes are the values (a :class:`WalkObjective`), recording
    after every batch the cumulative evaluations and the best cost so far, and the best values."""

    stage = None  # an all-genes objective for the optimizers' progress labels

    def __init__(self, walk, seed_values: NDArray[np.float64] | None):
        self.walk = walk
        self.seed_values = seed_values
        self.lower, self.upper, self.gene_names = walk.lower, walk.upper, walk.gene_names
        self.evaluations = 0
        self.best_cost = math.inf
        self.best_values: NDArray[np.float64] | None = None
        self.history: list[tuple[int, float]] = []

    def __call__(self, values) -> NDArray[np.float64]:
        values = np.atleast_2d(np.asarray(values, dtype=float))
        cost = np.asarray(self.walk(values), dtype=float)
        key = np.where(np.isfinite(cost), cost, np.inf)
        i = int(np.argmin(key))
        if key[i] < self.best_cost:
            self.best_cost, self.best_values = float(key[i]), values[i].copy()
        self.evaluations += values.shape[0]
        self.history.append((self.evaluations, -self.best_cost))
        return cost


def stage_optimizer(name: str, budget: int, start: str, backend):
    """The registered optimizer ``name`` with the reward study's settings (:data:`REWARD_SETTINGS`)
    for a ``budget`` of evaluations through ``backend`` (serial for the walks: the objective
    threads its own physics); returns (optimizer, its settings as a dict)."""
    from . import registry

    settings = registry.settings_from(name, budget, REWARD_SETTINGS[start].get(name, {}))
    if getattr(settings, "generations", 1) < 1:
        raise ValueError(f"a budget of {budget} evaluations is below one {registry.label(name)} generation after the first "
                         f"{getattr(settings, 'population', '?')}")
    optimizer = registry.create(name, settings, backend, progress=False, checkpoint_every=10**9)
    return optimizer, settings.to_dict()


def run_search(name: str, *, start: str, budget: int, seed: int, gait: str, out_dir: str | Path,
               start_path: str | Path | None = None, workers: int = 2) -> dict[str, Any]:
    """One run: ``name`` maximises the reward for ``budget`` evaluations from ``start``; writes and
    returns ``out_dir/result.json`` (the best genome in the ``assets/genomes`` format, its walk figures,
    the best-reward-so-far history, evaluations and seconds)."""
    from nao_cpg_env import evaluate_population
    from nao_cpg_env.networks import paper_network
    from nao_cpg_env.genomes import genome_record, resolve_genome

    from .backends import SerialBackend
    from .protocol import WalkObjective
    from .results import write_json

    if start not in STARTS:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    if budget < 1:
        raise ValueError(f"budget must be >= 1 evaluation, got {budget}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    net = paper_network(gait)
    anchor = resolve_genome(start_path, gait)  # the genome a fit start searches around (default: shipped)
    t0 = time.perf_counter()
    if name == PPO:
        start_reward = None
        if start == "fit":  # as for the others: the start genome's walk is the first evaluation
            start_reward = float(evaluate_population(anchor[None, :], gait=gait, workers=workers)[0]["reward"])
        genome, history, evaluations, extra = _run_ppo(out, budget=budget - (start == "fit"), seed=seed, gait=gait,
                                                       start=start, anchor_path=start_path)
        if start_reward is not None:
            history = [(1, start_reward)] + [(e + 1, max(r, start_reward)) for e, r in history]
            evaluations += 1
            if start_reward > extra["policy_reward"]:
                genome = anchor
    else:
        genes = np.arange(net.n_genes)
        # the NaoCPG-v0 reward itself: no gait-quality term
        walk = WalkObjective(net, gait, genes, anchor, fit_weight=1.0, workers=workers, quality_weight=0.0)
        objective = RecordingObjective(walk, anchor.copy() if start == "fit" else None)
        if start == "fit":  # the start genome is known: every optimizer's best begins at its reward
            objective(anchor[None, :])
        optimizer, settings = stage_optimizer(name, budget - objective.evaluations, start, SerialBackend())
        rng = np.random.Generator(np.random.PCG64([seed, 11]))
        optimizer(objective, rng, None, lambda state: None)
        genome = objective.best_values if objective.best_values is not None else anchor
        history, evaluations, extra = objective.history, objective.evaluations, {"settings": settings}
    seconds = time.perf_counter() - t0
    info = evaluate_population(np.asarray(genome, dtype=float)[None, :], gait=gait, workers=workers)[0]
    record = genome_record(
        net, np.asarray(genome, dtype=float), optimizer=name, label=method_label(name), gait=gait, seed=int(seed), start=start,
        start_genome=str(start_path) if start_path else "shipped", budget=int(budget), evaluations=int(evaluations),
        reward=float(info["reward"]), figures={k: info.get(k) for k in WALK_FIGURES if k in info},
        history=[{"evaluations": int(e), "best_reward": float(r)} for e, r in history],
        seconds=float(seconds), evaluations_per_second=float(evaluations / seconds) if seconds > 0 else None, **extra)
    write_json(out / "result.json", record)
    return record


def _run_ppo(out: Path, *, budget: int, seed: int, gait: str, start: str, anchor_path) -> tuple:
    """PPO through ``nao-cpg train-genome-rl`` (its YAML block ``NaoCPG-v0``); budget - 1 training
    steps, the last evaluation being the policy's mean genome."""
    from .commands import train_genome_rl as module
    from .config_files import config_file
    argv = ["--algo", "ppo", "--timesteps", str(max(budget - 1, 1)), "--seed", str(seed), "--n-envs", str(PPO_N_ENVS),
            "--gait", gait, "--out", str(out / "ppo"), "--no-tensorboard", "--history-every", "16"]
    if start == "fit":
        # offsets from the start genome, initial std START_SPREAD of each gene's range (2 START_SPREAD in [-1, 1]
        # units); the learning rate scaled down by as much as the std, or the first update's Adam steps move
        # the mean genome by many stds (docs/rl.md)
        from . import rl

        hp = rl.load_hyperparams(config_file("ppo.yaml"), rl.GENOME_ENV)
        std0 = math.exp(float(hp["policy_kwargs"]["log_std_init"]))
        lr = float(hp["learning_rate"]) * (2 * START_SPREAD) / std0
        argv += ["--anchor", str(anchor_path) if anchor_path else "shipped",
                 "--hyperparams", f"policy_kwargs.log_std_init={math.log(2 * START_SPREAD):.6f}", f"learning_rate={lr:.3e}"]
    result = module.main(argv)
    history = [(h["evaluations"], h["best_reward"]) for h in result["history"]]
    final = max(float(result["best_sampled_reward"]), float(result["mean_genome_reward"]))
    history.append((int(result["evaluations"]), max(final, history[-1][1] if history else -math.inf)))
    return (np.asarray(result["genome"], dtype=float), history, int(result["evaluations"]),
            {"settings": {"chosen": result["chosen"], "training_timesteps": result["training_timesteps"],
                          "n_envs": result["n_envs"], "anchor": result.get("anchor")}, "policy_reward": final})


def summarise_rewards(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per start and optimizer: the best reward (mean, sd, min, max over seeds), how many best genomes
    walk the scored cycles without falling (or failing), their forward distance and fit error (%), evaluations, seconds."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["start"], r["optimizer"]), []).append(r)
    rows = []
    for (start, name), runs in groups.items():
        rewards = np.array([r["reward"] for r in runs], dtype=float)
        forward = np.array([r["figures"].get("forward_distance", np.nan) for r in runs], dtype=float)
        fit = 100.0 * np.array([r["figures"].get("fit_error", np.nan) for r in runs], dtype=float)
        rows.append({
            "start": start, "optimizer": name, "label": method_label(name), "seeds": [r["seed"] for r in runs],
            "reward_mean": float(rewards.mean()), "reward_sd": float(rewards.std()), "reward_min": float(rewards.min()),
            "reward_max": float(rewards.max()),
            "walking": int(sum(not (r["figures"].get("fell", True) or r["figures"].get("failed", False)) for r in runs)),
            "forward_mean": float(np.nanmean(forward)), "fit_error_percent_mean": float(np.nanmean(fit)),
            "evaluations": [int(r["evaluations"]) for r in runs], "seconds_mean": float(np.mean([r["seconds"] for r in runs])),
            "best_run_seed": int(runs[int(np.argmax(rewards))]["seed"]),
        })
    return {"rows": rows}


def summary_table(summary: dict[str, Any], n_cycles: int) -> str:
    """The summary as markdown, one row per start and optimizer."""
    head = ["start", "optimizer", "best reward (mean ± sd)", "[min, max]", f"no fall in {n_cycles} cycles", "forward (m)",
            "fit error (%)", "evaluations", "s per run"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in summary["rows"]:
        n = len(r["seeds"])
        lines.append("| " + " | ".join([
            r["start"], r["label"], f"{r['reward_mean']:.2f} ± {r['reward_sd']:.2f}", f"[{r['reward_min']:.2f}, {r['reward_max']:.2f}]",
            f"{r['walking']}/{n}", f"{r['forward_mean']:.3f}", f"{r['fit_error_percent_mean']:.1f}",
            f"{min(r['evaluations'])}–{max(r['evaluations'])}" if min(r["evaluations"]) != max(r["evaluations"]) else str(r["evaluations"][0]),
            f"{r['seconds_mean']:.0f}"]) + " |")
    return "\n".join(lines) + "\n"


def plot_reward_convergence(path: Path, records: Sequence[dict[str, Any]], title: str) -> None:
    """Best reward so far against evaluations: median over seeds, min-max band, per start and optimizer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    starts = sorted({r["start"] for r in records}, key=STARTS.index)
    fig, axes = plt.subplots(1, len(starts), figsize=(6 * len(starts), 4), squeeze=False)
    for ax, start in zip(axes[0], starts):
        for name in dict.fromkeys([*reward_optimizers(), *(r["optimizer"] for r in records)]):
            runs = [r for r in records if r["start"] == start and r["optimizer"] == name and r["history"]]
            if not runs:
                continue
            top = max(r["history"][-1]["evaluations"] for r in runs)
            grid = np.linspace(1, top, 200)
            curves = []
            for r in runs:
                e = np.array([h["evaluations"] for h in r["history"]], dtype=float)
                b = np.array([h["best_reward"] for h in r["history"]], dtype=float)
                idx = np.searchsorted(e, grid, side="right") - 1
                curves.append(b[np.clip(idx, 0, None)])  # before the first batch ends: its best
            c = np.array(curves)
            line = ax.plot(grid, np.median(c, axis=0), label=method_label(name))[0]
            ax.fill_between(grid, np.min(c, axis=0), np.max(c, axis=0), color=line.get_color(), alpha=0.15)
        ax.set_title(f"start: {start}")
        ax.set_xlabel("evaluations (walks)")
        ax.set_ylabel("best reward so far")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def load_records(out_dir: Path) -> list[dict[str, Any]]:
    """Every ``runs/*/result.json`` under ``out_dir``."""
    return [json.loads(p.read_text()) for p in sorted(Path(out_dir).glob("runs/*/result.json"))]
