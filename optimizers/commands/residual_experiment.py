"""Does a residual policy help the CPG? Train it over several seeds, then walk CPG and CPG + residual
with and without pushes (same seeds) and check the issue's targets.

    nao-cpg residual-experiment --algo ppo --seeds 0 1 2 --timesteps 100000 --n-envs 2 \
        --train-push --episodes 10 --out results/residual_experiment

For each training seed: ``nao-cpg train-residual`` (skipped when ``DIR/runs/<algo>_s<seed>/model.zip``
exists and ``--reuse``), then ``--episodes`` walks of ``--n-cycles`` cycles per condition
(no pushes / pushes) for the pure CPG and the CPG + residual. Targets, per training seed:
under pushes the residual falls less than the pure CPG; without pushes it walks at least
as far. Writes ``DIR/summary.json`` (per seed: both evaluations, the verdicts, training
time and steps per second; overall: whether every seed meets both targets, the total CPU
minutes) and prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import finite_float, positive_int, probability, seed as seed_arg



NAME = "residual-experiment"
ORDER = 63
HELP = "train residual policies over seeds and test them against the pure CPG, with and without pushes"


def resume_hint(args: argparse.Namespace) -> str:
    """Finished runs are kept on disk; ``--reuse`` skips them."""
    command = _args.recorded_command(args)
    return command if " --reuse" in command else f"{command} --reuse"


def configure(p: argparse.ArgumentParser) -> None:
    from optimizers.walking_table import DEFAULT_SEED, TABLE_CYCLES, TABLE_PUSH_MAGNITUDE

    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    p.add_argument("--seeds", type=seed_arg, nargs="+", default=[0, 1, 2])
    p.add_argument("--timesteps", type=positive_int, default=None, help="env steps per training run (default: the YAML's)")
    p.add_argument("--n-envs", type=positive_int, default=None)
    p.add_argument("--train-push", action="store_true", help="train under random pushes")
    p.add_argument("--push-fraction", type=probability, default=0.5, help="with --train-push: fraction of the envs that push")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--genome", type=Path, default=None, help="genome JSON (default: the shipped one)")
    p.add_argument("--episodes", type=positive_int, default=10, help="walks per condition and controller")
    p.add_argument("--n-cycles", type=positive_int, default=TABLE_CYCLES)
    p.add_argument("--push-magnitude", type=finite_float(0.0), default=TABLE_PUSH_MAGNITUDE)
    p.add_argument("--eval-seed", type=seed_arg, default=DEFAULT_SEED)
    p.add_argument("--reuse", action="store_true", help="evaluate existing runs instead of retraining them")
    p.add_argument("--out", type=Path, default=Path("results") / "residual_experiment")


def verdicts(no_push: dict, push: dict) -> dict:
    """The issue's two targets for one trained policy."""
    return {
        "falls_less_under_pushes": push["residual"]["falls"]["mean"] < push["cpg"]["falls"]["mean"],
        "walks_at_least_as_far": no_push["residual"]["forward_distance"]["mean"] >= no_push["cpg"]["forward_distance"]["mean"],
        "walks_at_least_as_far_under_pushes": push["residual"]["forward_distance"]["mean"] >= push["cpg"]["forward_distance"]["mean"],
    }


def main(argv=None) -> dict:
    """``nao-cpg residual-experiment`` called from Python; returns its summary."""
    return execute(_args.parse(configure, argv, "nao-cpg residual-experiment"))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0


def execute(args: argparse.Namespace) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from optimizers.commands import evaluate_residual as eval_script
    from optimizers.commands import train_residual as train_script

    runs = []
    t_start = time.perf_counter()
    for seed in args.seeds:
        run_dir = args.out / "runs" / f"{args.algo}_s{seed}"
        if not (args.reuse and (run_dir / "model.zip").is_file()):
            cmd = ["--algo", args.algo, "--seed", str(seed), "--out", str(run_dir)]
            if args.timesteps is not None:
                cmd += ["--timesteps", str(args.timesteps)]
            if args.n_envs is not None:
                cmd += ["--n-envs", str(args.n_envs)]
            if args.train_push:
                cmd += ["--push", "--push-magnitude", str(args.push_magnitude), "--push-fraction", str(args.push_fraction)]
            if args.genome is not None:
                cmd += ["--genome", str(args.genome)]
            if args.hyperparams:
                cmd += ["--hyperparams", *args.hyperparams]
            print(f"training seed {seed}: nao-cpg train-residual {' '.join(cmd)}", flush=True)
            train_script.main(cmd)
        train = json.loads((run_dir / "train.json").read_text())
        evals = {}
        for condition, push in (("no_push", False), ("push", True)):
            cmd = ["--model", str(run_dir / "model.zip"), "--episodes", str(args.episodes), "--n-cycles", str(args.n_cycles),
                   "--seed", str(args.eval_seed), "--push-magnitude", str(args.push_magnitude),
                   "--json", str(args.out / f"eval_{args.algo}_s{seed}_{condition}.json")] + (["--push"] if push else [])
            evals[condition] = eval_script.main(cmd)
        same_code = all(e["settings"].get("same_code_as_training") for e in evals.values())
        runs.append({"seed": seed, "train": train, "same_code_as_training": same_code, **{c: {k: _brief(v) for k, v in e.items() if k in ("cpg", "residual")}
                                                      for c, e in evals.items()},
                     "verdicts": verdicts(evals["no_push"], evals["push"])})
    summary = {
        "algo": args.algo, "seeds": args.seeds, "timesteps_per_seed": [r["train"]["timesteps"] for r in runs],
        "train_push": args.train_push, "push_fraction": args.push_fraction if args.train_push else 0.0,
        "push_magnitude": args.push_magnitude, "episodes": args.episodes,
        "n_cycles": args.n_cycles, "eval_seed": args.eval_seed,
        "training_minutes_per_seed": [r["train"]["minutes"] for r in runs],
        "training_minutes_total": sum(r["train"]["minutes"] for r in runs),
        "steps_per_second": [r["train"]["steps_per_second"] for r in runs],
        "cpu_count": os.cpu_count(), "wall_minutes": (time.perf_counter() - t_start) / 60.0,
        "all_seeds_fall_less_under_pushes": all(r["verdicts"]["falls_less_under_pushes"] for r in runs),
        "all_seeds_walk_at_least_as_far": all(r["verdicts"]["walks_at_least_as_far"] for r in runs),
        # the pure CPG walks the same genome with the same seeds for every training seed: its figures must agree
        # (they differ only if the environment's code or data changed during the experiment)
        "cpg_identical_across_seeds": all(r[c]["cpg"] == runs[0][c]["cpg"] for r in runs for c in ("no_push", "push")),
        "all_evaluated_on_training_code": all(r["same_code_as_training"] for r in runs),
        "runs": runs,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}, indent=2))
    for r in runs:
        print(f"seed {r['seed']}: " + ", ".join(
            f"{c} falls cpg {r[c]['cpg']['falls']['mean']:.2f} / residual {r[c]['residual']['falls']['mean']:.2f}, "
            f"forward cpg {r[c]['cpg']['forward_distance']['mean']:.3f} / residual {r[c]['residual']['forward_distance']['mean']:.3f} m"
            for c in ("no_push", "push")) + f"; {r['verdicts']}")
    print(f"wrote {args.out / 'summary.json'}")
    return summary


def _brief(block: dict) -> dict:
    return {k: v for k, v in block.items() if k != "episodes"}

