"""Compare the optimizers on equal evaluation budgets, same fitness and same seeds.

    nao-cpg compare --gait straight --evaluations 20000 --seeds 0 1 2 3 4 \\
        --optimizers ga cmaes random ga-joint cmaes-joint --out results/compare

``--evaluations`` is each run's total budget, split equally over its stages (five staged,
one for the ``-joint`` variants). GA: the paper's settings with as many generations as the
budget allows; CMA-ES: pycma's defaults with IPOP restarts; random: uniform genomes in the
bounds. Runs go one per worker (``--backend process|ray|serial``, ``--workers``), each
evaluating serially. Writes DIR/summary.json (per optimizer: final_error_median,
final_error_iqr, per-stage errors, evaluations_to_paper_error, seconds), DIR/table.md,
DIR/convergence.png (best error vs evaluations, median and IQR band, one panel per stage) and
every run's result.json under DIR/runs/<optimizer>/seed_<S>/.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import sys

from optimizers.commands import UserError, _args
from optimizers.commands._types import check_setting_types, key_value, positive_int, seed

NAME = "compare"
ORDER = 30
HELP = "compare optimizers on equal evaluation budgets, same fitness and seeds"


def configure(ap: argparse.ArgumentParser) -> None:
    from optimizers.backends import BACKENDS
    from optimizers.jobs import optimizer_names
    from optimizers.protocol import FITNESSES, GAITS, PHASES

    ap.add_argument("--gait", choices=GAITS, default="straight")
    ap.add_argument("--reference", default=None, help="reference file or gait name (default: the gait's own)")
    ap.add_argument("--evaluations", type=positive_int, default=20_000, help="total budget of every run")
    ap.add_argument("--seeds", type=seed, nargs="+", default=[0, 1, 2])
    ap.add_argument("--optimizers", nargs="+", choices=optimizer_names(), default=["ga", "cmaes", "random"])
    ap.add_argument("--fitness", choices=FITNESSES, default="fit")
    ap.add_argument("--phase", choices=PHASES, default="free")
    _args.add_objective_arguments(ap)
    ap.add_argument("--backend", choices=BACKENDS, default="process", help="how runs are spread over cores")
    ap.add_argument("--workers", type=positive_int, default=None, help="parallel runs (default: the CPU count)")
    ap.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    ap.add_argument("--set", dest="overrides", type=key_value, action="append", default=[], metavar="OPT.KEY=VALUE",
                    help="change one setting of an optimizer, e.g. ga.population=50 or cmaes.restarts=bipop (repeatable)")
    ap.add_argument("--out", type=Path, default=Path("results") / "compare")
    _args.add_output_arguments(ap, "keep the finished runs in DIR and continue the interrupted ones from their checkpoints")
    ap.add_argument("--replot", action="store_true", help="only redraw DIR/convergence.png and table.md from DIR/summary.json")
    ap.add_argument("--walk-table", action="store_true",
                    help="also walk each optimizer's best genome in MuJoCo (10 cycles, with and without pushes) "
                         "into DIR/walking_table.md, next to --genome-rl and --residual entries")
    ap.add_argument("--genome-rl", nargs="*", type=Path, default=[], help="result.json files of nao-cpg train-genome-rl")
    ap.add_argument("--residual", nargs="*", type=Path, default=[], help="model.zip files of nao-cpg train-residual")
    ap.add_argument("--walk-episodes", type=positive_int, default=5, help="walks per condition of a residual entry")
    ap.add_argument("--walk-seeds", type=positive_int, default=None,
                    help="seeds per robustness condition of the genome entries (default: the walking table's, 30)")
    ap.add_argument("--walk-cycles", type=positive_int, default=None, help="gait cycles per walk (default: 10)")


def parse_overrides(items: list) -> dict[str, dict]:
    """``[("ga.population", 50)]`` (or ``["ga.population=50"]``) -> ``{"ga": {"population": 50}}``
    (values read as YAML scalars, NaN refused); each value's type is checked against the
    optimizer's settings class, so ``ga.population=abc`` fails before any run."""
    from optimizers import registry

    out: dict[str, dict] = {}
    for item in items:
        key, value = key_value(item) if isinstance(item, str) else item
        base, dot, field = key.partition(".")
        if not dot or not field:
            raise ValueError(f"--set {key}={value!r}: expected OPT.KEY=VALUE, e.g. ga.population=50")
        if base not in registry.names():
            raise ValueError(f"--set {key}={value!r}: optimizer must be one of {registry.names()}")
        out.setdefault(base, {})[field] = value
    for base, fields in out.items():
        check_setting_types(fields, type(registry.settings_from(base, None, {})), f"--set {base}")
    return out


def main(argv: list[str] | None = None) -> int:
    """``nao-cpg compare`` called from Python with ``argv``."""
    return run(_args.parse(configure, argv, "nao-cpg compare"))


def resume_hint(args: argparse.Namespace) -> str:
    return _args.resume_command(_args.recorded_command(args))


def run(args: argparse.Namespace) -> int:
    from optimizers.outdir import RunLock

    if args.replot:
        return replot(args.out)
    with RunLock(args.out):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from nao_cpg_env import paper
    from optimizers import jobs as runs
    from optimizers import registry
    from optimizers.results import write_json
    from optimizers.summaries import summarise_runs

    if args.replot:
        return replot(args.out)
    if len(set(args.seeds)) != len(args.seeds):
        raise UserError(f"--seeds repeats a seed: {args.seeds}")
    if args.evaluations < 5:
        raise UserError(f"--evaluations must be >= 5 (one per stage), got {args.evaluations}")
    overrides = parse_overrides(args.overrides)
    runs.objective_keys(args.objective, args.period_fit)  # a bad pair fails before any run
    for o in args.optimizers:  # bad settings fail before any run
        runs.job_settings(o, args.evaluations, overrides.get(registry.split_plan(o)[0]))
    _args.check_output_folder(args.out, args, ("summary.json",))
    jobs = [{"optimizer": o, "seed": s, "gait": args.gait, "reference": args.reference, "evaluations": args.evaluations,
             "fitness": args.fitness, "phase": args.phase, "overrides": overrides.get(registry.split_plan(o)[0]),
             **runs.objective_keys(args.objective, args.period_fit),
             "out": str(args.out / "runs" / o / f"seed_{s}")}
            for o in args.optimizers for s in args.seeds]
    t0 = time.perf_counter()

    def done(r):
        print(f"  {r['optimizer']:<12} seed {r['seed']}: final error {100 * r['final_error']:.2f} %, "
              f"{r['evaluations']} evaluations, {r['seconds']:.1f} s", flush=True)

    print(f"{len(jobs)} runs ({args.gait}, {args.evaluations} evaluations each, fitness {args.fitness})", flush=True)
    records, stopped = _args.run_jobs_cli(jobs, args, args.out, args.backend, args.workers, args.address, on_done=done)
    wall = time.perf_counter() - t0
    if not records:
        return stopped or 0
    summary = summarise_runs(records)
    command = _args.recorded_command(args)
    payload = {"gait": args.gait, "evaluations": args.evaluations, "seeds": args.seeds, "fitness": args.fitness,
               "objective": args.objective, "period_fit": args.period_fit, "overrides": overrides,
               "phase": args.phase, "paper_stage_errors": list(paper.STAGE_ERRORS), "wall_seconds": wall,
               "backend": args.backend, "workers": args.workers, "command": command,
               "optimizers": summary, "runs": records}
    if stopped is not None:  # the summary of the finished runs; --resume completes it
        finished = {(r["optimizer"], r["seed"]) for r in records}
        payload["interrupted"] = True
        payload["unfinished"] = [{"optimizer": j["optimizer"], "seed": j["seed"]} for j in jobs
                                 if (j["optimizer"], j["seed"]) not in finished]
    write_json(args.out / "summary.json", payload)
    if stopped is not None:
        print(f"wrote the summary of the {len(records)} finished runs to {args.out / 'summary.json'}", file=sys.stderr)
        return stopped
    print(write_figures(args.out, payload))
    if args.walk_table:
        print(write_walking_table(args, payload))
    print(f"wall {wall:.1f} s; wrote {args.out}")
    return 0


def write_walking_table(args, payload: dict) -> str:
    """DIR/walking_table.{json,md}: the best genome of each optimizer (and the RL entries) walked
    by :mod:`optimizers.walking_table`, the same figures and seeds as ``nao-cpg walking-table``."""
    from nao_cpg_env.atomic import atomic_write
    from optimizers import walking_table as wt
    from optimizers.results import write_json

    entries = {name: wt.genome_entry(path, args.gait) for name, path in wt.best_runs_of_compare(payload).items()}
    if args.genome_rl:
        entries["RL over the genome"] = wt.genome_entry(wt.best_genome_rl_result(args.genome_rl), args.gait)
    for model in args.residual:
        entries["CPG + residual" + (f" ({model.parent.name})" if len(args.residual) > 1 else "")] = wt.residual_entry(model)
    table = wt.walking_table(entries, episodes=args.walk_episodes, gait=args.gait, progress=lambda m: print(m, flush=True),
                             **wt.table_options(args.walk_seeds, args.walk_cycles))
    md = wt.table_markdown(table)
    write_json(args.out / "walking_table.json", table)
    atomic_write(args.out / "walking_table.md", md)
    return md


def write_figures(out: Path, payload: dict) -> str:
    """convergence.png and table.md of a summary payload; returns the table."""
    from nao_cpg_env.atomic import atomic_write
    from optimizers.comparison_plots import plot_convergence_bands
    from optimizers.summaries import summary_table

    title = (f"{payload['gait']} gait, {payload['evaluations']} evaluations per run, seeds "
             f"{' '.join(map(str, payload['seeds']))} (median and interquartile band)")
    plot_convergence_bands(out / "convergence.png", payload["runs"], title)
    table = summary_table(payload["optimizers"])
    atomic_write(out / "table.md", f"# {title}\n\n`{payload['command']}`\n\n{table}\n\n"
                                  f"Wall time {payload['wall_seconds']:.0f} s for {len(payload['runs'])} runs "
                                  f"(backend {payload['backend']}, workers {payload['workers'] or 'all cores'}).\n")
    return table


def replot(out: Path) -> int:
    path = out / "summary.json"
    if not path.is_file():
        raise FileNotFoundError(f"no summary at {path}")
    print(write_figures(out, json.loads(path.read_text())))
    return 0
