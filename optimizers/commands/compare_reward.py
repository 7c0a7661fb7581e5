"""GA, CMA-ES, random search and PPO over the genome on the NaoCPG-v0 reward, at equal budgets.

    nao-cpg compare-reward --evaluations 1024 --seeds 0 1 2 --starts fit scratch \
        --out results/compare_reward [--walk-table --residual results/residual_shipped/runs/ppo_s*/model.zip]

Every run maximises the environment's reward (4-cycle MuJoCo walk + fit error) for the same
number of walks; see ``optimizers.reward_search`` for how each optimizer starts. Runs whose
``DIR/runs/<start>_<optimizer>_s<seed>/result.json`` exists are kept with ``--resume`` (a run is
the unit of checkpointing: about a minute each). Writes ``DIR/summary.json``, ``DIR/table.md``,
``DIR/convergence.png``; with ``--walk-table`` the best genome of each optimizer (and any
``--residual`` policies, on their own CPG) is walked 10 cycles with and without pushes, same
seeds, into ``DIR/walking_table.{md,json}``. Prints the tables.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from optimizers.commands import UserError, _args
from optimizers.commands._types import positive_int, seed as seed_arg
from nao_cpg_env.paper import GAITS


NAME = "compare-reward"
ORDER = 70
HELP = "GA, CMA-ES, random search and PPO over the genome on the NaoCPG-v0 reward at equal budgets"


def resume_hint(args: argparse.Namespace) -> str:
    """Finished runs are kept on disk; ``--resume`` skips them."""
    command = _args.recorded_command(args)
    return command if " --resume" in command else f"{command} --resume"


def configure(p: argparse.ArgumentParser) -> None:
    from optimizers.reward_search import STARTS, reward_optimizers

    p.add_argument("--gait", choices=GAITS, default="straight")
    p.add_argument("--evaluations", type=positive_int, default=1024, help="walks per run (every optimizer the same)")
    p.add_argument("--seeds", type=seed_arg, nargs="+", default=[0, 1, 2])
    p.add_argument("--optimizers", nargs="+", choices=reward_optimizers(), default=list(reward_optimizers()))
    p.add_argument("--starts", nargs="+", choices=STARTS, default=["fit"])
    p.add_argument("--start-genome", type=Path, default=None, help="genome JSON a 'fit' start searches around (default: the shipped one)")
    p.add_argument("--workers", type=positive_int, default=2, help="physics threads of GA / CMA-ES / random search")
    p.add_argument("--resume", action="store_true", help="keep finished runs")
    p.add_argument("--walk-table", action="store_true", help="walk each optimizer's best genome 10 cycles, with and without pushes")
    p.add_argument("--residual", nargs="*", type=Path, default=[], help="residual policies (model.zip) for the walking table")
    p.add_argument("--walk-episodes", type=positive_int, default=5, help="walks per condition of a residual entry")
    p.add_argument("--walk-seeds", type=positive_int, default=None,
                   help="seeds per robustness condition of the genome entries (default: the walking table's, 30)")
    p.add_argument("--walk-cycles", type=positive_int, default=None, help="gait cycles per walk (default: 10)")
    p.add_argument("--out", type=Path, default=Path("results") / "compare_reward")


def main(argv=None) -> dict:
    """``nao-cpg compare-reward`` called from Python; returns its summary."""
    return execute(_args.parse(configure, argv, "nao-cpg compare-reward"))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0


def execute(args: argparse.Namespace) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from nao_cpg_env.envs.evaluation import N_CYCLES
    from optimizers import reward_search as rs
    from optimizers.results import write_json

    if args.evaluations < 1:
        raise UserError(f"--evaluations must be >= 1, got {args.evaluations}")
    if args.start_genome is not None and not args.start_genome.is_file():
        raise UserError(f"--start-genome: no genome file at {args.start_genome}")
    for model in args.residual:
        if not model.is_file():
            raise UserError(f"--residual: no model at {model}")
    args.out.mkdir(parents=True, exist_ok=True)
    for start in args.starts:
        for seed in args.seeds:
            for name in args.optimizers:
                run_dir = args.out / "runs" / f"{start}_{name}_s{seed}"
                if args.resume and (run_dir / "result.json").is_file():
                    continue
                r = rs.run_search(name, start=start, budget=args.evaluations, seed=seed, gait=args.gait, out_dir=run_dir,
                                  start_path=args.start_genome, workers=args.workers)
                print(f"{start:8s} {rs.method_label(name):20s} seed {seed}: reward {r['reward']:.2f} after {r['evaluations']} walks "
                      f"({r['seconds']:.0f} s), fell {r['figures'].get('fell')}, forward {r['figures'].get('forward_distance', float('nan')):.3f} m",
                      flush=True)
    records = [r for r in rs.load_records(args.out) if r["start"] in args.starts and r["optimizer"] in args.optimizers
               and r["seed"] in args.seeds and r["budget"] == args.evaluations and r["gait"] == args.gait]
    summary = rs.summarise_rewards(records)
    summary.update({"gait": args.gait, "budget": args.evaluations, "seeds": args.seeds, "n_cycles": N_CYCLES,
                    "start_spread": rs.START_SPREAD, "cpu_count": os.cpu_count(),
                    "command": _args.recorded_command(args)})
    table = rs.summary_table(summary, N_CYCLES)
    title = f"{args.gait} gait: best NaoCPG-v0 reward, {args.evaluations} walks per run, seeds {args.seeds}"
    (args.out / "table.md").write_text(f"{title}\n\n{table}")
    rs.plot_reward_convergence(args.out / "convergence.png", records, title)
    print(table)

    if args.walk_table:
        from optimizers import walking_table as wt

        entries = {}
        for row in summary["rows"]:
            best = args.out / "runs" / f"{row['start']}_{row['optimizer']}_s{row['best_run_seed']}" / "result.json"
            entries[f"{row['label']} ({row['start']}, seed {row['best_run_seed']})"] = wt.genome_entry(best, args.gait)
        if "fit" in args.starts:
            from nao_cpg_env.genomes import resolve_genome

            entries["start genome (fit optimum)"] = wt.WalkEntry(genome=resolve_genome(args.start_genome, args.gait),
                                                                 source=str(args.start_genome or "shipped"))
        for model in args.residual:
            entries[f"CPG + residual ({model.parent.name})"] = wt.residual_entry(model)
        walk = wt.walking_table(entries, episodes=args.walk_episodes, gait=args.gait, progress=lambda m: print(m, flush=True),
                             **wt.table_options(args.walk_seeds, args.walk_cycles))
        write_json(args.out / "walking_table.json", walk)
        md = wt.table_markdown(walk)
        (args.out / "walking_table.md").write_text(md)
        summary["walking_table"] = str(args.out / "walking_table.md")
        print(md)
    write_json(args.out / "summary.json", {**summary, "runs": [{k: r[k] for k in ("start", "optimizer", "seed", "reward", "evaluations", "seconds", "figures")} for r in records]})
    print(f"wrote {args.out / 'summary.json'}")
    return summary

