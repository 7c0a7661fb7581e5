"""Sweep optimizer settings x seeds, in parallel, into one CSV and a plot.

    nao-cpg sweep --config configs/sweep_cmaes.yaml
    nao-cpg sweep --config configs/sweep_ga.yaml --workers 2 --out results/sweep_ga

The YAML config names the ``optimizer`` (ga, cmaes, random, or a ``-joint`` variant), the
total ``evaluations`` per run, the ``seeds``, and the settings points: a ``grid`` (every
combination of the listed values) and/or a ``list`` of explicit points. A point may also set
``optimizer`` or ``evaluations`` (so the budget can be swept); every other key is a field of
that optimizer's settings (GASettings, CMAESSettings, RandomSearchSettings). Optional keys:
``gait``, ``reference``, ``fitness``, ``phase``, ``objective`` (window / cycle), ``period_fit``
(term / retime), ``backend`` (serial / process / ray),
``workers``, ``address``, ``out``; the command line overrides the last four. Writes
DIR/sweep.csv (one row per run), DIR/sweep.json and DIR/sweep.png.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from pathlib import Path

from optimizers.commands import _args
from optimizers.commands._types import positive_int

NAME = "sweep"
ORDER = 40
HELP = "sweep optimizer settings x seeds into one CSV and a plot"


def load_config(path: Path) -> dict:
    import yaml

    if not path.is_file():
        raise FileNotFoundError(f"no sweep config at {path}")
    try:
        config = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(config, dict):
        raise ValueError(f"{path} must hold a mapping (optimizer, evaluations, seeds, grid / list)")
    return config


def configure(ap: argparse.ArgumentParser) -> None:
    from optimizers.backends import BACKENDS

    ap.add_argument("--config", type=Path, required=True, help="sweep YAML (see configs/)")
    ap.add_argument("--backend", choices=BACKENDS, default=None, help="default: the config's, else process")
    ap.add_argument("--workers", type=positive_int, default=None)
    ap.add_argument("--address", default=None)
    ap.add_argument("--out", type=Path, default=None, help="default: the config's 'out', else results/sweep_<name>")
    _args.add_output_arguments(ap, "keep the finished runs in DIR and continue the interrupted ones from their checkpoints")


def main(argv: list[str] | None = None) -> int:
    """``nao-cpg sweep`` called from Python with ``argv``."""
    return run(_args.parse(configure, argv, "nao-cpg sweep"))


def resume_hint(args: argparse.Namespace) -> str:
    return _args.resume_command(_args.recorded_command(args))


def run(args: argparse.Namespace) -> int:
    from nao_cpg_env.atomic import atomic_write
    from optimizers import sweeps
    from optimizers.outdir import RunLock
    from optimizers.comparison_plots import plot_sweep
    from optimizers.results import write_json
    from optimizers.summaries import summarise_runs, summary_table

    config = load_config(args.config)
    name = str(config.get("name", args.config.stem))
    out = args.out or Path(config.get("out") or Path("results") / f"sweep_{name}")
    points = sweeps.sweep_points(config)
    jobs = sweeps.sweep_jobs(config, out)
    backend = args.backend or config.get("backend", "process")
    workers = args.workers or config.get("workers")
    with RunLock(out):
        _args.check_output_folder(out, args, ("sweep.json",))
        print(f"{len(points)} settings points x {len(config.get('seeds', [0]))} seeds = {len(jobs)} runs", flush=True)
        t0 = time.perf_counter()
        records, stopped = _args.run_jobs_cli(
            jobs, args, out, backend, workers, args.address or config.get("address"),
            on_done=lambda r: print(f"  {r['label']} seed {r['seed']}: {100 * r['final_error']:.2f} % "
                                    f"({r['seconds']:.1f} s)", flush=True))
        wall = time.perf_counter() - t0
        if not records:
            return stopped or 0
        points_of = {(job["label"], job["seed"]): job["point"] for job in jobs}
        for r in records:
            r["point"] = points_of[(r["label"], r["seed"])]
        rows = sweeps.sweep_rows(records, points)
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
        atomic_write(out / "sweep.csv", text.getvalue())
        command = _args.recorded_command(args)
        summary = summarise_runs(records)
        payload = {"config": config, "command": command, "wall_seconds": wall, "points": points, "summary": summary,
                   "rows": rows}
        if stopped is not None:
            payload["interrupted"] = True
        write_json(out / "sweep.json", payload)
        if stopped is not None:
            print(f"wrote the {len(records)} finished runs to {out / 'sweep.csv'} and sweep.json", file=sys.stderr)
            return stopped
    plot_sweep(out / "sweep.png", records, f"sweep {name}: {config.get('gait', 'straight')} gait, seeds {config.get('seeds', [0])}")
    print(summary_table(summary))
    print(f"wall {wall:.1f} s; wrote {out / 'sweep.csv'}, sweep.json, sweep.png")
    return 0
