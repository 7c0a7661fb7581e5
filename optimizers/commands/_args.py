"""Pieces shared by the ``nao-cpg`` subcommands: the run arguments of a fit, the recorded
command line, the packaged hyperparameter files, the protocol call with its exit codes and the
printed stage table."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any, Callable

from optimizers.commands._types import finite_float, positive_int, seed
from optimizers.config_files import config_file  # noqa: F401  (the commands' hyperparameter files)


def parse(configure: Callable[[argparse.ArgumentParser], None], argv: list[str] | None,
          prog: str = "nao-cpg") -> argparse.Namespace:
    """``argv`` parsed by a parser that ``configure`` fills (a subcommand called from Python)."""
    parser = argparse.ArgumentParser(prog=prog)
    configure(parser)
    args = parser.parse_args(argv)
    if not hasattr(args, "command_line"):
        args.command_line = f"{prog} " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    return args


def recorded_command(args: argparse.Namespace) -> str:
    """The ``nao-cpg ...`` line that reproduces this run (set by :func:`optimizers.commands.main`)."""
    return getattr(args, "command_line", None) or "nao-cpg " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def parse_key_values(items: list[str], flag: str) -> list[tuple[str, str]]:
    """``["population=50"]`` -> ``[("population", "50")]``; a ``UserError`` names an item without ``=``."""
    from optimizers.commands import UserError

    pairs = []
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise UserError(f"{flag} {item!r}: expected KEY=VALUE, e.g. population=50")
        pairs.append((key.strip(), value))
    return pairs


def add_run_arguments(ap: argparse.ArgumentParser, default_out: Path) -> None:
    """The arguments of every fit (reference, seed, staging, backend, resume)."""
    from nao_cpg_env.paper import GAITS
    from optimizers.backends import BACKENDS
    from optimizers.protocol import FITNESSES, PHASES, WALK_OBJECTIVES

    ap.add_argument("--gait", choices=GAITS, default="straight")
    ap.add_argument("--reference", default=None, help="reference CSV (e.g. a NAO log) or shipped gait name; default: the gait's own")
    ap.add_argument("--period", type=period_type(), default=None,
                    help="reference period in s (default: the shipped gait's, or detected)")
    ap.add_argument("--seed", type=seed, default=0)
    ap.add_argument("--out", type=Path, default=default_out)
    ap.add_argument("--plan", choices=("staged", "joint"), default="staged", help="joint: all genes at once (the comparison)")
    ap.add_argument("--phase", choices=PHASES, default="free",
                    help="free: best global time shift of the reference, chosen in stage 1 and kept; fixed: none")
    ap.add_argument("--fitness", choices=FITNESSES, default="fit",
                    help="fit: trajectory fit only (the paper); walk / fit+walk: add a MuJoCo walking stage")
    ap.add_argument("--walk-objective", choices=WALK_OBJECTIVES, default="nominal",
                    help="what the walking stage scores: nominal (one nominal walk), robust (the robustness "
                         "benchmark's seeded search subset) or improve (that subset, no walker target worse "
                         "than the fit genome's; docs/robustness.md)")
    ap.add_argument("--fit-window", type=finite_float(0.0), nargs=2, metavar=("START", "END"), default=None,
                    help="seconds of CPG simulation the fitness (and every reported error) covers; default 10 15 (Fig. 5)")
    add_objective_arguments(ap)
    add_neuron_peak_argument(ap)
    ap.add_argument("--retime", action="store_true",
                    help="after the fit stages, scale every time constant so that the settled period is the "
                         "reference's (the orbit's shape kept; docs/fit.md)")
    ap.add_argument("--substeps", default="auto",
                    help="CPG Heun steps per 10 ms output step: auto (the accurate default, docs/cpg.md) or an int (1: the paper's)")
    ap.add_argument("--no-integration-check", action="store_true",
                    help="score each batch's best genome without checking it at twice its substeps (the check "
                         "keeps a rhythm of the integration error out of the results; docs/fit.md)")
    ap.add_argument("--straight-genome", default=None,
                    help="circular gait: result.json or genome JSON whose inhibition genes stay frozen (default: assets/genomes/straight_v1.json)")
    add_circular_inhibition_argument(ap)
    ap.add_argument("--workers", type=positive_int, default=None)
    ap.add_argument("--backend", choices=BACKENDS, default="serial")
    ap.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    add_output_arguments(ap, "continue the run from DIR/checkpoint.npz")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--no-figures", action="store_true")


def add_objective_arguments(ap: argparse.ArgumentParser, default: str = "window") -> None:
    """``--objective`` and ``--period-fit``: the fit objective of every run (nao_cpg_env.fit, docs/fit.md)."""
    from nao_cpg_env.fit import OBJECTIVES, PERIOD_FITS

    ap.add_argument("--objective", choices=OBJECTIVES, default=default,
                    help="window: the paper's 10-15 s fit; cycle: the settled orbit, 4 periods from 20 s plus a "
                         f"period and an amplitude term (default {default}; docs/fit.md)")
    ap.add_argument("--period-fit", choices=PERIOD_FITS, default="term",
                    help="cycle objective: term scores the orbit as it runs (a period error through the period term); "
                         "retime scores each genome retimed to the reference period and retimes each stage's best "
                         "(docs/fit.md)")


def add_neuron_peak_argument(ap: argparse.ArgumentParser) -> None:
    """``--neuron-peak``: after stage 1, the hip pitches' neurons output-scaled to this peak (docs/fit.md)."""
    ap.add_argument("--neuron-peak", type=finite_float(0.0, min_open=True), default=None, metavar="Y",
                    help="after stage 1, scale the hip pitches' tonic input and divide their output gains so that "
                         "their neurons' largest output on the settled orbit is Y (their joints' shape unchanged; the "
                         "drive the later stages get on that scale; default: as found, the paper's; docs/fit.md)")


def add_circular_inhibition_argument(ap: argparse.ArgumentParser) -> None:
    """``--circular-inhibition``: a circular fit's inhibition frozen from a straight genome or fitted (docs/fit.md)."""
    from optimizers.protocol import CIRCULAR_INHIBITIONS

    ap.add_argument("--circular-inhibition", choices=CIRCULAR_INHIBITIONS, default="straight",
                    help="circular gait: straight keeps the straight genome's inhibition frozen (the paper's); fit "
                         "fits it with the circular gait, each stage its own connections (docs/fit.md)")


def period_type():
    """``--period``: seconds within the plausible range of the reference loader."""
    from nao_cpg_env.reference import PERIOD_RANGE

    return finite_float(*PERIOD_RANGE)


def add_output_arguments(ap: argparse.ArgumentParser, resume_help: str) -> None:
    """``--resume``, ``--overwrite`` and ``--allow-out-of-range``: how a run treats its output
    folder (docs/robustness.md) and an implausible reference."""
    ap.add_argument("--resume", action="store_true", help=resume_help)
    ap.add_argument("--overwrite", action="store_true",
                    help="replace the result or checkpoint already in --out (default: refuse)")
    ap.add_argument("--allow-out-of-range", action="store_true",
                    help="accept reference angles outside the NAO joint ranges")


def run_config(args: argparse.Namespace, settings):
    """The :class:`optimizers.protocol.RunConfig` of the shared run arguments, with ``settings``
    (the optimizer's); raises ``ValueError`` naming a bad value."""
    from nao_cpg_env import paper
    from optimizers.protocol import RunConfig

    window = paper.FIT_WINDOW if args.fit_window is None else tuple(args.fit_window)
    substeps = getattr(args, "substeps", "auto")
    if substeps != "auto":
        try:
            substeps = int(substeps)
        except ValueError:
            raise ValueError(f"--substeps must be 'auto' or an integer >= 1, got {substeps!r}") from None
    return RunConfig(gait=args.gait, reference=args.reference, period=args.period, seed=args.seed, plan=args.plan,
                     phase=args.phase, fitness=args.fitness, window=window, straight_genome=args.straight_genome,
                     settings=settings, allow_out_of_range=args.allow_out_of_range,
                     objective=getattr(args, "objective", "window"), substeps=substeps,
                     walk_objective=getattr(args, "walk_objective", "nominal"), retime=getattr(args, "retime", False),
                     period_fit=getattr(args, "period_fit", "term"),
                     integration_check=not getattr(args, "no_integration_check", False),
                     neuron_peak=getattr(args, "neuron_peak", None),
                     circular_inhibition=getattr(args, "circular_inhibition", "straight"))


def run_protocol_cli(cfg, args: argparse.Namespace, command: str,
                     optimizer: Callable[[Any], Any] | None = None) -> dict | int:
    """``run_protocol`` with the command's arguments; on SIGINT / SIGTERM (after the checkpoint)
    prints the command that resumes and returns 128 + the signal instead of the result."""
    from optimizers.checkpoint import Interrupted
    from optimizers.protocol import run_protocol

    try:
        result = run_protocol(cfg, args.out, resume=args.resume, backend=args.backend, workers=args.workers,
                              address=args.address, progress=not args.no_progress, figures=not args.no_figures,
                              command=command, optimizer=optimizer, overwrite=args.overwrite)
        warn_untrusted_integration(result.get("integration", {}), args.out / "result.json")
        return result
    except Interrupted as exc:
        import signal

        print(f"\nstopped by {signal.Signals(exc.signum).name} after a checkpoint; resume with: {resume_command(command)}",
              file=sys.stderr)
        return 128 + exc.signum


def warn_untrusted_integration(integration: dict, path: Path) -> None:
    """A line on stderr where the result's genome diverges when its whole network is integrated, or
    where its default integration is not the converged one (``nao_cpg_env.genomes.integration_record``)."""
    if integration.get("diverges"):
        print(f"warning: {path}: the genome's CPG diverges when the whole network is integrated at its "
              f"{integration['substeps']} substeps (a stage fitted an integration error; docs/fit.md)", file=sys.stderr)
    elif integration.get("trusted") is False:
        print(f"warning: {path}: the genome's default integration ({integration['substeps']} substeps) is "
              f"{integration['error_vs_converged']} from the converged one (docs/fit.md)", file=sys.stderr)


def resume_command(command: str) -> str:
    """``command`` with ``--resume`` (once) and without ``--overwrite`` (which would start afresh)."""
    words = [w for w in shlex.split(command) if w != "--overwrite"]
    if "--resume" not in words:
        words.append("--resume")
    return " ".join(shlex.quote(w) for w in words)


def run_jobs_cli(jobs: list[dict], args: argparse.Namespace, out: Path, backend: str, workers, address,
                 on_done: Callable[[dict], None] | None = None):
    """``run_jobs`` for ``compare`` / ``sweep`` into the folder ``out``, which the command holds
    (:class:`optimizers.outdir.RunLock`) and which must be fresh unless ``--resume`` /
    ``--overwrite``. Returns (records of the finished jobs, the exit code when interrupted or
    None): on Ctrl-C the finished records come back, with the resume command printed."""
    from optimizers.jobs import JobsInterrupted, run_jobs

    for job in jobs:
        job.update(resume=bool(args.resume), overwrite=bool(args.overwrite),
                   allow_out_of_range=bool(getattr(args, "allow_out_of_range", False)))
    try:
        return run_jobs(jobs, backend, workers, address, on_done=on_done), None
    except JobsInterrupted as exc:
        from optimizers.jobs import finished_record

        # a job that wrote its record as the signal landed is finished too (--resume reuses it)
        records = [r if r is not None else finished_record(job) for r, job in zip(exc.records, jobs)]
        finished = [r for r in records if r is not None]
        print(f"\n{exc}; resume with: {resume_command(recorded_command(args))}", file=sys.stderr, flush=True)
        return finished, 128 + (exc.signum or 0) if exc.signum else 1


def check_output_folder(out: Path, args: argparse.Namespace, names: tuple[str, ...]) -> None:
    """``OutputError`` unless ``out`` is fresh (no ``names``, no run under ``out/runs``) or the
    command continues (``--resume``) or replaces (``--overwrite``) what is there."""
    from optimizers.outdir import OutputError, check_fresh

    check_fresh(out, resume=args.resume, overwrite=args.overwrite, names=names)
    if not (args.resume or args.overwrite):
        found = sorted(p.relative_to(out).as_posix() for pattern in ("runs/**/result.json", "runs/**/checkpoint.*")
                       for p in out.glob(pattern))
        if found:
            raise OutputError(f"{out} already holds runs ({found[0]}{' and more' if len(found) > 1 else ''}): "
                              "add --resume to continue them, --overwrite to replace them, or choose another --out")


def print_stage_table(result: dict, title: str) -> None:
    """Each stage's relative error beside the paper's, and the whole-network mean."""
    from nao_cpg_env.paper import STAGE_ERRORS

    print(f"\n{title}: {result['evaluations']} evaluations in {result['seconds']:.1f} s")
    print("| stage | genes | relative error | paper |")
    print("|---|---|---|---|")
    for s in result["stages"]:
        paper_err = f"{100 * STAGE_ERRORS[s['stage'] - 1]:.1f} %" if s["stage"] else ""
        print(f"| {s['stage'] or 'joint'} | {len(s['genes'])} | {100 * s['relative_error']:.2f} % | {paper_err} |")
    print(f"mean over the 8 joints (whole network): {100 * result['relative_error_mean']:.2f} %")
    lc = result.get("limit_cycle")
    if lc:
        period = "not periodic" if lc["period"] is None else f"period {lc['period']:.3f} s"
        late, own = lc["relative_error_late_mean"], lc["relative_error_late_best_shift_mean"]
        late = "-" if late is None else f"{100 * late:.2f} % ({100 * own:.2f} % at its own best shift)"
        print(f"left running: {period} (reference {lc['reference_period']:.3f} s); mean error over "
              f"{lc['late_window'][0]:.0f}-{lc['late_window'][1]:.0f} s {late}")
