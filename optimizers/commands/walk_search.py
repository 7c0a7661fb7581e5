"""The physics stage alone: search for a better walker from a genome file, scored in MuJoCo.

    nao-cpg walk-search --gait straight --genome assets/genomes/straight.json --optimizer cmaes \
        --evaluations 2000 --set sigma0=0.03 --objective robust --out runs/walk_straight

The same stage as ``nao-cpg fit --fitness walk`` runs after the five fit stages, started from
``--genome`` instead of a fresh fit: ``--optimizer`` (any registered one, ``--set KEY=VALUE``
for its settings, ``--evaluations`` its budget) moves every free gene (the circular gait's
inhibition genes stay those of its genome, as the paper stages them) to minimise
``--objective``: ``robust`` walks each candidate under the robustness benchmark's seeded search
subset (``nao_cpg_env.robustness.SEARCH_CONDITIONS``, seeds away from the benchmark's) and
scores the gait-quality cost against the walker targets plus falls; ``improve`` walks the same
subset but ranks any candidate behind a reference walker on any walker target of its nominal
runs (or on falls and progress) behind every candidate that is not (``--against FILE``, default
the start genome; ``--tolerance``), so the search cannot trade one target for another; ``nominal`` is the fit command's walking stage
(one nominal walk). ``--fitness fit+walk`` adds the trajectory-fit
error. The result is the search's best genome, or the start genome where the search found
nothing better. Writes DIR/result.json (a genome file, with the stage's history and its command) and
DIR/walk_checkpoint.npz after every generation (``--resume`` continues it). ``--controller FILE``
starts from a feedback controller file's genome and walks every candidate under its feedback, closed
loop, and also writes DIR/controller.json (the found genome with that feedback). Check the result
on the whole benchmark with ``nao-cpg robustness --controller DIR/result.json``.
See docs/robustness.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from optimizers.commands import UserError, _args
from optimizers.commands._types import finite_float, positive_int, seed

NAME = "walk-search"
ORDER = 58
HELP = "search for a better walker from a genome, scored in MuJoCo (nominal walk or the robustness subset)"


def configure(ap: argparse.ArgumentParser) -> None:
    from nao_cpg_env.paper import GAITS
    from optimizers import registry
    from optimizers.protocol import WALK_OBJECTIVES

    ap.add_argument("--gait", choices=GAITS, default="straight")
    ap.add_argument("--genome", type=Path, default=None, help="start genome file (default: the gait's shipped genome)")
    ap.add_argument("--controller", type=Path, default=None, metavar="FILE",
                    help="a feedback controller file: start from its genome and walk every candidate (and the "
                         "--against walker) under its feedback, closed loop; also writes DIR/controller.json "
                         "(robust and improve objectives)")
    ap.add_argument("--optimizer", choices=registry.names(), default="cmaes")
    ap.add_argument("--evaluations", type=positive_int, required=True, help="budget of the search (genomes walked)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="one setting of the optimizer, e.g. sigma0=0.03 or population=12 (repeatable)")
    ap.add_argument("--objective", choices=WALK_OBJECTIVES, default="robust")
    ap.add_argument("--subset-seeds", type=positive_int, default=None, metavar="N",
                    help="robust / improve: seeds per condition of the search subset (default: the benchmark's "
                         "SEARCH_SEEDS)")
    ap.add_argument("--subset-cycles", type=positive_int, default=None, metavar="N",
                    help="robust / improve: gait cycles per subset run (default: SEARCH_CYCLES)")
    ap.add_argument("--subset-conditions", default=None, metavar="A,B,...",
                    help="robust / improve: the search subset's benchmark conditions (default: SEARCH_CONDITIONS; "
                         "improve needs nominal)")
    ap.add_argument("--against", type=Path, default=None, metavar="FILE",
                    help="--objective improve: the walker no target may fall behind (a genome file of the gait; "
                         "default the start genome)")
    ap.add_argument("--tolerance", type=finite_float(0.0), default=0.0,
                    help="--objective improve: how much worse than --against a term may be, in the targets' scale "
                         "units (0.05: 0.75 mm of clearance, 0.1 mm/cycle of slip; default 0)")
    ap.add_argument("--fitness", choices=("walk", "fit+walk"), default="walk",
                    help="fit+walk: add the trajectory-fit error to the walking cost")
    ap.add_argument("--gene-kinds", default=None, metavar="KIND,...",
                    help="search only these kinds of genes (internal, external, inhibition; default: every free gene)")
    ap.add_argument("--seed", type=seed, default=0)
    ap.add_argument("--workers", type=positive_int, default=1, help="physics threads")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--resume", action="store_true", help="continue DIR/walk_checkpoint.npz")
    ap.add_argument("--finish", action="store_true",
                    help="search no further: write DIR/result.json from DIR/walk_checkpoint.npz's best so far "
                         "(same arguments as the interrupted run)")
    ap.add_argument("--overwrite", action="store_true", help="replace a result or checkpoint already in --out")
    ap.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from nao_cpg_env.genomes import resolve_genome
    from optimizers import registry
    from optimizers.outdir import RunLock, check_fresh
    from optimizers.protocol import WALK_CHECKPOINT_NAME, RunConfig, network_for

    net = network_for(args.gait)
    args.feedback = None
    if args.controller is not None:
        from nao_cpg_env.controller_file import read_controller

        if args.genome is not None:
            raise UserError("give --genome or --controller (whose genome is the start), not both")
        try:
            args.feedback = read_controller(args.controller, gait=args.gait)
        except (OSError, ValueError) as exc:
            raise UserError(f"--controller {args.controller}: {exc}") from None
        if not args.feedback.kinds:
            raise UserError(f"--controller {args.controller} has no feedback: give it as --genome")
        if args.objective == "nominal":
            raise UserError("--controller walks the candidates on the benchmark's closed-loop path: "
                            "use --objective robust or improve")
    if (args.subset_seeds or args.subset_cycles or args.subset_conditions) and args.objective == "nominal":
        raise UserError("--subset-seeds, --subset-cycles and --subset-conditions set the search subset of "
                        "--objective robust or improve")
    if args.subset_conditions is not None:
        from nao_cpg_env.robustness import select_conditions

        args.subset_conditions = [c.strip() for c in args.subset_conditions.split(",") if c.strip()]
        try:
            select_conditions(args.subset_conditions)
        except ValueError as exc:
            raise UserError(f"--subset-conditions: {exc}") from None
    genome = np.clip(args.feedback.genome if args.feedback is not None else resolve_genome(args.genome, args.gait),
                     net.lower, net.upper)
    if (args.against is not None or args.tolerance) and args.objective != "improve":
        raise UserError(f"--against and --tolerance are for --objective improve, not {args.objective!r}")
    reference = None if args.against is None else np.clip(resolve_genome(args.against, args.gait), net.lower, net.upper)
    frozen = {i for i, k in enumerate(net.gene_kinds) if k == "inhibition"} if args.gait == "circular" else set()
    if args.gene_kinds is not None:
        kinds = {k.strip() for k in args.gene_kinds.split(",") if k.strip()}
        unknown = kinds - set(net.gene_kinds)
        if unknown or not kinds:
            raise UserError(f"--gene-kinds {args.gene_kinds!r}: known kinds are {', '.join(sorted(set(net.gene_kinds)))}")
        frozen |= {i for i, k in enumerate(net.gene_kinds) if k not in kinds}
    if len(frozen) == net.n_genes:
        raise UserError("no gene left to search (the circular gait's inhibition genes stay frozen)")
    frozen = np.array(sorted(frozen), dtype=np.intp)
    overrides = dict(_args.parse_key_values(args.overrides, "--set"))
    settings = registry.settings_from(args.optimizer, args.evaluations, overrides)
    cfg = RunConfig(gait=args.gait, seed=args.seed, fitness=args.fitness, walk_objective=args.objective)
    command = _args.recorded_command(args)
    with RunLock(args.out):
        if args.finish:
            best, stage = _best_so_far(args, net, genome, frozen, settings, reference)
        else:
            check_fresh(args.out, resume=args.resume, overwrite=args.overwrite, names=("result.json", WALK_CHECKPOINT_NAME))
            best, stage = _search(args, net, genome, frozen, settings, cfg, command, reference)
            if stage is None:
                return best
        _write(args, net, genome, best, stage, command)
    return 0


def _search(args, net, genome, frozen, settings, cfg, command, reference):
    """The search; ``(exit status, None)`` when a signal stopped it (after its checkpoint)."""
    from optimizers.checkpoint import Interrupted
    from optimizers.protocol import WALK_CHECKPOINT_NAME, optimize_walk

    try:
        best, stage = optimize_walk(cfg, net, genome, frozen, "serial", args.workers, None, not args.no_progress,
                                    checkpoint_path=args.out / WALK_CHECKPOINT_NAME, resume=args.resume,
                                    optimizer=args.optimizer, objective=args.objective, settings=settings,
                                    reference=reference, tolerance=args.tolerance, feedback=args.feedback,
                                    subset_seeds=args.subset_seeds, subset_cycles=args.subset_cycles,
                                    subset_conditions=args.subset_conditions)
    except Interrupted as exc:
        import signal
        import sys

        print(f"\nstopped by {signal.Signals(exc.signum).name} after a checkpoint; resume with: "
              f"{_args.resume_command(command)}, or keep the best so far with --finish", file=sys.stderr)
        return 128 + exc.signum, None
    return best, stage


def _best_so_far(args, net, genome, frozen, settings, reference):
    """The best genome of the checkpoint in DIR and a stage record saying where the search stopped."""
    import numpy as np

    from optimizers import registry
    from optimizers.backends import make_backend
    from optimizers.checkpoint import as_data, load_checkpoint
    from optimizers.protocol import WALK_CHECKPOINT_NAME, array_digest, improvement_record, walk_objective

    path = args.out / WALK_CHECKPOINT_NAME
    if not path.is_file():
        raise UserError(f"--finish needs the search's checkpoint {path}")
    ck = load_checkpoint(path)
    made = ck.get("config", {})
    if made.get("gait") != args.gait or made.get("optimizer") != args.optimizer or made.get("settings") != as_data(settings.to_dict()):
        raise UserError(f"{path} was made by another search (gait, optimizer or settings); give the same arguments")
    if args.feedback is not None:
        from nao_cpg_env.controller_file import feedback_block

        if made.get("feedback") != as_data(feedback_block(args.feedback)):
            raise UserError(f"{path} was made under another feedback (--controller); give the same arguments")
    state = ck["state"]
    genes = np.array([g for g in range(net.n_genes) if g not in set(frozen.tolist())], dtype=np.intp)
    objective = walk_objective(args.objective, net, args.gait, genes, genome,
                               fit_weight=1.0 if args.fitness == "fit+walk" else 0.0, workers=args.workers,
                               reference=reference, tolerance=args.tolerance, feedback=args.feedback,
                               subset_seeds=args.subset_seeds, subset_cycles=args.subset_cycles)
    if args.objective != "nominal" and (made.get("seeds"), made.get("n_cycles"), made.get("conditions")) != (
            objective.seeds, objective.n_cycles, list(objective.conditions)):
        raise UserError(f"{path} was made on another search subset (--subset-seeds, --subset-cycles, "
                        "--subset-conditions); give the same arguments")
    optimizer = registry.create(args.optimizer, settings, make_backend("serial"), progress=False)
    optimizer.bind(objective)
    if len(optimizer.best(state)) != genes.size:
        raise UserError(f"{path} was made with other --gene-kinds or another gait")
    best = genome.copy()
    best[genes] = optimizer.best(state)
    if args.objective == "improve" and (made.get("reference_genome_sha"), made.get("tolerance")) != (
            array_digest(objective.reference), objective.tolerance):
        raise UserError(f"{path} was made against another reference walker (--against); give the same arguments")
    history = [float(h) for h in state.history]
    start_cost = float(objective(genome[genes][None, :])[0])
    terms = improvement_record(objective, best) if args.objective == "improve" else {}
    if args.feedback is not None:
        from nao_cpg_env.controller_file import feedback_block

        terms["feedback"] = feedback_block(args.feedback)
    return best, {"fitness": args.fitness, "objective": args.objective, "optimizer": args.optimizer, **terms,
                  "settings": settings.to_dict(), "n_cycles": objective.n_cycles, "cost_of_fit_optimum": start_cost,
                  "best_cost": float(min(history)), "history": history, "evaluations": int(state.evaluations),
                  "seconds": float(ck["seconds"]), "stopped_early": True}


def _write(args, net, genome, best, stage, command) -> None:
    import numpy as np

    from nao_cpg_env.genomes import genome_record, write_genome

    # the search's best, unless it does no better than the start genome (then the start is the result)
    stage["improved"] = bool(stage["best_cost"] < stage["cost_of_fit_optimum"])
    if not stage["improved"]:
        best = genome
    start = args.genome or args.controller or f"shipped {args.gait}"
    if args.objective == "improve":
        stage["against"] = str(args.against or start)
    record = genome_record(net, best, gait=args.gait, seed=args.seed, command=command, fitness=args.fitness,
                           start_genome=str(start), walk_stage=stage)
    path = write_genome(args.out / "result.json", record)
    if args.feedback is not None:  # the found genome under the feedback it was searched with
        import dataclasses

        from nao_cpg_env.controller_file import write_controller

        spec = dataclasses.replace(args.feedback, genome=np.asarray(best, dtype=float), genome_file=None,
                                   genome_sha256=None, provenance={"made_by": command,
                                                                   "feedback_from": str(args.controller)})
        print(f"wrote {write_controller(args.out / 'controller.json', spec, genome_file=path)}")
        path = args.out / "controller.json"
    print(f"{args.objective} walking cost: start {stage['cost_of_fit_optimum']:.3f}, best {stage['best_cost']:.3f} "
          f"after {stage['evaluations']} evaluations ({stage['seconds']:.0f} s)"
          + ("" if stage["improved"] else "; no better than the start genome, which is the result"))
    print(f"wrote {path}; check it on the whole benchmark: nao-cpg robustness --controller {path} --out DIR")
