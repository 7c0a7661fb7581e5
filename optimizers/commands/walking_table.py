"""The walking table: each optimizer's best genome, the shipped genome and other genome files compared
on the robustness benchmark's conditions, same seeds, success with 95 % Wilson intervals.

    nao-cpg walking-table --compare results/compare/summary.json \
        --genome shipped=assets/genomes/straight.json --seeds 30 --out results/walking_table
    nao-cpg walking-table ... --residual runs/residual/ppo_s0/model.zip --episodes 20

Entries: the best run (lowest final error) of each optimizer in ``--compare`` (a
``nao-cpg compare`` ``summary.json``), ``--genome NAME=FILE`` genome files, the best of the
``--genome-rl`` results (highest reward) and each ``--residual`` model. Genome entries walk
the benchmark conditions ``--conditions`` (default: nominal and 15 N pushes along and across
the heading) with ``--seeds`` seeds each for ``--n-cycles`` cycles, all in one batched run; a
difference in success is reported only where the intervals are disjoint. Residual policies walk
the same conditions and seeds closed loop (beside the CPG under each, as ``NAME: pure CPG``), and
both also walk ``--episodes`` times in NaoCPGResidual-v0 with and without ``--push-magnitude``
pushes. Writes
``DIR/walking_table.json`` and ``DIR/walking_table.md`` and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import finite_float, positive_int, seed
from nao_cpg_env.paper import GAITS



NAME = "walking-table"
ORDER = 71
HELP = "compare genomes (and residual policies) on the robustness conditions, same seeds, with intervals"


def configure(p: argparse.ArgumentParser) -> None:
    from optimizers.walking_table import DEFAULT_SEED, TABLE_CONDITIONS, TABLE_CYCLES, TABLE_PUSH_MAGNITUDE, TABLE_SEEDS

    p.add_argument("--compare", type=Path, default=None, help="summary.json of nao-cpg compare")
    p.add_argument("--genome", nargs="*", default=[], metavar="NAME=FILE", help="extra genome files")
    p.add_argument("--genome-rl", nargs="*", type=Path, default=[], help="result.json files of nao-cpg train-genome-rl")
    p.add_argument("--residual", nargs="*", type=Path, default=[], help="model.zip files of nao-cpg train-residual")
    p.add_argument("--gait", choices=GAITS, default="straight")
    p.add_argument("--conditions", default=",".join(TABLE_CONDITIONS), metavar="A,B,...",
                   help="robustness benchmark conditions of the genome entries (default: %(default)s)")
    p.add_argument("--seeds", type=positive_int, default=TABLE_SEEDS, help="seeds per condition (default: %(default)s)")
    p.add_argument("--base-seed", type=seed, default=None, help="first seed (default: the benchmark's)")
    p.add_argument("--workers", type=positive_int, default=2, help="physics threads")
    p.add_argument("--episodes", type=positive_int, default=5, help="walks per condition of a residual entry")
    p.add_argument("--n-cycles", type=positive_int, default=TABLE_CYCLES)
    p.add_argument("--push-magnitude", type=finite_float(0.0), default=TABLE_PUSH_MAGNITUDE)
    p.add_argument("--seed", type=seed, default=DEFAULT_SEED, help="first episode seed of the residual entries")
    p.add_argument("--out", type=Path, default=Path("results") / "walking_table")


def main(argv=None) -> dict:
    """``nao-cpg walking-table`` called from Python; returns its summary."""
    return execute(_args.parse(configure, argv, "nao-cpg walking-table"))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0


def execute(args: argparse.Namespace) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from optimizers import walking_table as wt

    entries: dict[str, wt.WalkEntry] = {}
    if args.compare is not None:
        if not args.compare.is_file():
            raise FileNotFoundError(f"no compare summary at {args.compare}")
        for name, path in wt.best_runs_of_compare(json.loads(args.compare.read_text())).items():
            entries[name] = wt.genome_entry(path, args.gait)
    for item in args.genome:
        if "=" not in item:
            raise ValueError(f"--genome {item!r} must look like NAME=FILE")
        name, path = item.split("=", 1)
        entries[name] = wt.genome_entry(path, args.gait)
    if args.genome_rl:
        entries["RL over the genome"] = wt.genome_entry(wt.best_genome_rl_result(args.genome_rl), args.gait)
    for i, model in enumerate(args.residual):
        entries["CPG + residual" + (f" ({model.parent.name})" if len(args.residual) > 1 else "")] = wt.residual_entry(model)
    if not entries:
        raise ValueError("nothing to walk: give --compare, --genome, --genome-rl or --residual")
    from nao_cpg_env.robustness import MIN_SEEDS

    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    if args.seeds < MIN_SEEDS:
        raise ValueError(f"--seeds must be >= {MIN_SEEDS}: with fewer, a 95 % interval cannot tell a controller that "
                         f"always walks from a coin flip (got {args.seeds})")
    table = wt.walking_table(entries, episodes=args.episodes, seed=args.seed, gait=args.gait, n_cycles=args.n_cycles,
                             push_magnitude=args.push_magnitude, conditions=conditions, seeds=args.seeds,
                             base_seed=args.base_seed, workers=args.workers, progress=lambda m: print(m, flush=True))
    md = wt.table_markdown(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "walking_table.json").write_text(json.dumps(table, indent=2) + "\n")
    (args.out / "walking_table.md").write_text(md)
    print(md)
    print(f"wrote {args.out}")
    return table

