"""The walking table: each optimizer's best genome, and the CPG + residual policy, walked in MuJoCo
for 10 cycles without and with pushes, same seeds, same figures.

    nao-cpg walking-table --compare results/compare/summary.json \
        --genome-rl runs/genome_rl/ppo_s*/result.json --residual runs/residual/ppo_s0/model.zip \
        --episodes 5 --out results/walking_table

Entries: the best run (lowest final error) of each optimizer in ``--compare`` (a
``nao-cpg compare`` ``summary.json``), ``--genome NAME=FILE`` genome files (e.g.
``shipped=assets/genomes/straight.json``), the best of the ``--genome-rl`` results
(highest reward) and each ``--residual`` model. Writes ``DIR/walking_table.json`` and
``DIR/walking_table.md`` and prints the table.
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
HELP = "walk the best genomes and residual policies 10 cycles with and without pushes, same seeds"


def configure(p: argparse.ArgumentParser) -> None:
    from optimizers.walking_table import DEFAULT_SEED, TABLE_PUSH_MAGNITUDE, TABLE_CYCLES

    p.add_argument("--compare", type=Path, default=None, help="summary.json of nao-cpg compare")
    p.add_argument("--genome", nargs="*", default=[], metavar="NAME=FILE", help="extra genome files")
    p.add_argument("--genome-rl", nargs="*", type=Path, default=[], help="result.json files of nao-cpg train-genome-rl")
    p.add_argument("--residual", nargs="*", type=Path, default=[], help="model.zip files of nao-cpg train-residual")
    p.add_argument("--gait", choices=GAITS, default="straight")
    p.add_argument("--episodes", type=positive_int, default=5)
    p.add_argument("--n-cycles", type=positive_int, default=TABLE_CYCLES)
    p.add_argument("--push-magnitude", type=finite_float(0.0), default=TABLE_PUSH_MAGNITUDE)
    p.add_argument("--seed", type=seed, default=DEFAULT_SEED)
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
    table = wt.walking_table(entries, episodes=args.episodes, seed=args.seed, gait=args.gait, n_cycles=args.n_cycles,
                             push_magnitude=args.push_magnitude, progress=lambda m: print(m, flush=True))
    md = wt.table_markdown(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "walking_table.json").write_text(json.dumps(table, indent=2) + "\n")
    (args.out / "walking_table.md").write_text(md)
    print(md)
    print(f"wrote {args.out}")
    return table

