"""Fit a CPG network to a reference gait with the paper's staged genetic algorithm.

    python scripts/run_ga.py --gait straight --seed 0 --out runs/straight_s0
    python scripts/run_ga.py --gait circular --seed 0 --out runs/circular_s0 --straight-genome runs/straight_s0/result.json
    python scripts/run_ga.py --gait straight --reference my_nao_log.csv --period 3.0 --seed 1 --out runs/mylog

Defaults are the paper's (population 200, 500 generations, 10-bit genes, generation gap
0.9, ranking + SUS, single-point crossover 0.7, mutation rate 0.5 read as 0.5 expected
bit flips per 10-bit gene; ``--mutation-mode per-chromosome`` (0.5 per chromosome) or
``per-bit`` (the literal per-bit reading) for the others).
Writes DIR/result.json, table.md/.csv, inhibition.csv, fit.png, convergence.png and
DIR/checkpoint.pkl (after every generation and on SIGINT/SIGTERM; ``--resume`` continues
it bit-identically). ``--walk`` (or ``--fitness walk|fit+walk``) also walks the best genome
in MuJoCo for 10 cycles into walk.json (``--video``: walk.mp4).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run from a source checkout without installing
    sys.path.insert(0, str(ROOT))


def build_parser() -> argparse.ArgumentParser:
    from nao_cpg_env import paper
    from optimizers.cli import add_run_arguments
    from optimizers.encoding import CODINGS
    from optimizers.operators import MUTATION_MODES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(ap, ROOT / "results" / "ga")
    ap.add_argument("--population", type=int, default=paper.GA_POPULATION)
    ap.add_argument("--generations", type=int, default=paper.GA_GENERATIONS)
    ap.add_argument("--bits", type=int, default=paper.GA_BITS_PER_GENE, help="binary digits per gene")
    ap.add_argument("--generation-gap", type=float, default=paper.GA_GENERATION_GAP)
    ap.add_argument("--crossover-rate", type=float, default=paper.GA_CROSSOVER_RATE)
    ap.add_argument("--mutation-rate", type=float, default=paper.GA_MUTATION_RATE)
    ap.add_argument("--mutation-mode", choices=MUTATION_MODES, default="per-gene",
                    help="per-chromosome: rate = expected flipped bits per offspring (p_bit = rate/L); "
                         "per-gene: rate = expected flips per gene (p_bit = rate/bits); per-bit: p_bit = rate")
    ap.add_argument("--coding", choices=CODINGS, default="binary",
                    help="gene code: plain binary (the paper's 'binary digits') or Gray (the Sheffield toolbox's other code)")
    ap.add_argument("--stall", type=int, default=None, help="end a stage after this many generations without improvement")
    ap.add_argument("--walk", action="store_true", help="walk the best genome in MuJoCo (walk.json)")
    ap.add_argument("--walk-cycles", type=int, default=10)
    ap.add_argument("--video", action="store_true", help="with the walk: record walk.mp4")
    ap.add_argument("--ship", action="store_true", help="write the genome to assets/genomes/<gait>.json (with this command and seed)")
    return ap


def config_from_args(args):
    from optimizers.ga import GASettings
    from optimizers.cli import run_config

    settings = GASettings(population=args.population, generations=args.generations, bits_per_gene=args.bits,
                          generation_gap=args.generation_gap, crossover_rate=args.crossover_rate,
                          mutation_rate=args.mutation_rate, mutation_mode=args.mutation_mode,
                          coding=args.coding, stall_generations=args.stall)
    return run_config(args, settings)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from optimizers.cli import command_line, print_stage_table, run_protocol_cli
    from optimizers.protocol import walk_genome

    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    command = command_line("run_ga.py", argv)
    result = run_protocol_cli(cfg, args, command)
    if isinstance(result, int):
        return result
    print_stage_table(result, f"{args.gait} gait, {args.plan} GA, seed {args.seed}")
    if args.walk or args.video or cfg.fitness != "fit":
        walk = walk_genome(cfg.gait, result["genome"], args.out, cycles=args.walk_cycles, video=args.video)
        print(f"walk ({args.walk_cycles} cycles): fell={walk['fell']}, forward {walk['forward_per_cycle']:.3f} m/cycle, "
              f"yaw {walk['yaw_per_step']:.3f} rad/step")
    if args.ship:
        import json

        import numpy as np

        from optimizers.protocol import network_for
        from optimizers.results import genome_record, write_json

        walk_path = args.out / "walk.json"
        walk = json.loads(walk_path.read_text()) if walk_path.is_file() else {}
        record = genome_record(network_for(cfg.gait), np.array(result["genome"]), gait=cfg.gait, seed=cfg.seed,
                               command=command, fitness=cfg.fitness, relative_error_mean=result["relative_error_mean"],
                               relative_error_per_joint=result["relative_error_full_network"],
                               walk={k: walk.get(k) for k in ("cycles", "fell", "forward_per_cycle", "yaw_per_step")})
        write_json(ROOT / "assets" / "genomes" / f"{cfg.gait}.json", record)
        print(f"shipped assets/genomes/{cfg.gait}.json")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
