"""Fit a CPG network to a reference gait with any registered optimizer, staged like the paper or joint.

    nao-cpg fit --gait straight --seed 0 --out runs/straight_s0                      # the paper's staged GA
    nao-cpg fit --gait circular --seed 0 --out runs/circular_s0 --straight-genome runs/straight_s0/result.json
    nao-cpg fit --optimizer cmaes --evaluations 50000 --set restarts=bipop --out runs/cmaes_s0
    nao-cpg fit --gait straight --reference my_nao_log.csv --period 3.0 --seed 1 --out runs/mylog
    nao-cpg fit ... --resume                                                          # continue DIR/checkpoint.npz

``--optimizer`` picks a registered optimizer (``ga``: the paper's settings, population 200,
500 generations, 10-bit genes, generation gap 0.9, ranking + SUS, crossover 0.7, mutation
rate 0.5 per gene); ``--set KEY=VALUE`` changes one field of its settings (repeatable; the
fields are listed in docs/optimizers.md); ``--evaluations`` is the budget of the whole run,
split equally over its stages (five staged, one joint); without it each optimizer runs its
own defaults. Writes DIR/result.json, table.md/.csv, inhibition.csv, fit.png, convergence.png,
limit_cycle.png and DIR/checkpoint.npz (after every generation and on SIGINT/SIGTERM;
``--resume`` continues it bit-identically). ``--walk`` also walks the best genome in MuJoCo
for 10 cycles into walk.json (``--video``: walk.mp4). See docs/ga.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from optimizers.commands import UserError, _args
from optimizers.commands._types import positive_int

NAME = "fit"
ORDER = 20
HELP = "fit a CPG network to a reference gait with a registered optimizer (staged or joint)"


#: ``--FLAG VALUE`` -> ``--set FIELD=VALUE`` (the flags of the paper's GA; any optimizer with that field takes them).
SHORTHANDS: dict[str, str] = {
    "population": "population", "generations": "generations", "bits": "bits_per_gene",
    "generation-gap": "generation_gap", "crossover-rate": "crossover_rate", "mutation-rate": "mutation_rate",
    "mutation-mode": "mutation_mode", "coding": "coding", "stall": "stall_generations",
}


def configure(ap: argparse.ArgumentParser) -> None:
    from optimizers import registry

    _args.add_run_arguments(ap, Path("results") / "fit")
    ap.add_argument("--optimizer", choices=registry.names(), default="ga")
    ap.add_argument("--evaluations", type=positive_int, default=None,
                    help="budget of the whole run, split equally over its stages (default: the optimizer's own settings)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="one setting of the optimizer, e.g. population=50, mutation_mode=per-bit, sigma0=0.1 (repeatable)")
    shorthands = ap.add_argument_group("shorthands for --set (the GA's usual settings)")
    for flag, field in SHORTHANDS.items():
        shorthands.add_argument(f"--{flag}", dest=f"set_{field}", default=None, metavar="VALUE",
                                help=f"--set {field}=VALUE")
    ap.add_argument("--walk", action="store_true", help="walk the best genome in MuJoCo (walk.json)")
    ap.add_argument("--walk-cycles", type=positive_int, default=10)
    ap.add_argument("--video", action="store_true", help="with the walk: record walk.mp4")
    ap.add_argument("--ship", action="store_true",
                    help="make the genome the gait's shipped one (the package's genomes/<gait>.json, with this command and seed)")


def resume_hint(args: argparse.Namespace) -> str:
    return _args.resume_command(_args.recorded_command(args))


def settings_of(args: argparse.Namespace):
    """The optimizer settings of the parsed arguments (``ValueError`` naming a bad one)."""
    from optimizers import registry
    from optimizers.staging import N_STAGES

    overrides = dict(_args.parse_key_values(args.overrides, "--set"))
    for field in SHORTHANDS.values():
        if getattr(args, f"set_{field}", None) is not None:
            overrides[field] = getattr(args, f"set_{field}")
    per_stage = None
    if args.evaluations is not None:
        stages = 1 if args.plan == "joint" else N_STAGES
        if args.evaluations < stages:
            raise UserError(f"--evaluations must be >= {stages} (one per stage), got {args.evaluations}")
        per_stage = args.evaluations // stages
    return registry.settings_from(args.optimizer, per_stage, overrides)


def run(args: argparse.Namespace) -> int:
    from optimizers import registry
    from optimizers.protocol import walk_genome

    if args.walk_cycles < 1:
        raise UserError(f"--walk-cycles must be >= 1, got {args.walk_cycles}")
    settings = settings_of(args)
    cfg = _args.run_config(args, settings)
    command = _args.recorded_command(args)
    result = _args.run_protocol_cli(
        cfg, args, command,
        optimizer=lambda pool: registry.create(args.optimizer, settings, pool, progress=not args.no_progress))
    if isinstance(result, int):
        return result
    _args.print_stage_table(result, f"{args.gait} gait, {args.plan} {registry.label(args.optimizer)}, seed {args.seed}")
    if args.walk or args.video or cfg.fitness != "fit":
        walk = walk_genome(cfg.gait, result["genome"], args.out, cycles=args.walk_cycles, video=args.video)
        print(f"walk ({args.walk_cycles} cycles): fell={walk['fell']}, forward {walk['forward_per_cycle']:.3f} m/cycle, "
              f"yaw {walk['yaw_per_step']:.3f} rad/step")
    if args.ship:
        ship(args, cfg, result, command)
    print(f"wrote {args.out}")
    return 0


def ship(args: argparse.Namespace, cfg, result: dict, command: str) -> None:
    """The run's genome as the gait's shipped genome, with its provenance."""
    import json

    import numpy as np

    from nao_cpg_env.genomes import genome_record, ship_genome
    from optimizers.protocol import network_for

    walk_path = args.out / "walk.json"
    walk = json.loads(walk_path.read_text()) if walk_path.is_file() else {}
    record = genome_record(network_for(cfg.gait), np.array(result["genome"]), gait=cfg.gait, seed=cfg.seed,
                           command=command, fitness=cfg.fitness, relative_error_mean=result["relative_error_mean"],
                           relative_error_per_joint=result["relative_error_full_network"],
                           walk={k: walk.get(k) for k in ("cycles", "fell", "forward_per_cycle", "yaw_per_step")})
    print(f"shipped {ship_genome(cfg.gait, record)}")
