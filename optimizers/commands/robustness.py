"""Walk one controller under the versioned robustness conditions (friction, mass, servo gain, delay,
pushes, slopes, an uneven floor, the timestep, identified servos) and report success with 95 %
Wilson intervals and the gait-quality figures per condition.

Writes DIR/robustness.json (every run), DIR/robustness.md (the table) and DIR/robustness.png
(success per condition). See docs/robustness.md for the conditions, the seeds and what an
interval of the default seed count can and cannot tell.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from optimizers.commands._types import positive_int, seed
from nao_cpg_env.paper import GAITS

NAME = "robustness"
ORDER = 57
HELP = "robustness benchmark of a controller: success with 95 %% intervals and gait figures per condition"


def configure(parser: argparse.ArgumentParser) -> None:
    # defaults are the versioned set's (nao_cpg_env.robustness), resolved in run(): --help stays light
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--controller", type=Path, metavar="FILE",
                        help="genome JSON (assets/genomes/*.json or an optimizer's result.json: the open-loop CPG) "
                             "or a controller file (a genome with feedback gains, e.g. nao-cpg tune-feedback's "
                             "controller.json: stepped closed loop inside the physics)")
    source.add_argument("--residual", metavar="MODEL.zip|shipped",
                        help="a residual policy (nao-cpg train-residual's model.zip, or 'shipped': the one under "
                             "assets/policies/) over the genome it was trained on, stepped closed loop (needs the rl extra)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--gait", choices=GAITS, default=None,
                        help="the controller's gait (default: the one its file names; a mismatch is an error)")
    parser.add_argument("--seeds", type=positive_int, default=None, help="seeds per condition (default: the versioned set's)")
    parser.add_argument("--base-seed", type=seed, default=None, help="first seed (default: the versioned set's)")
    parser.add_argument("--conditions", default=None, metavar="A,B,...",
                        help="comma-separated condition names (default: the whole versioned set)")
    parser.add_argument("--cycles", type=positive_int, default=None, help="gait cycles per run (default: the versioned set's, 30)")
    parser.add_argument("--workers", type=positive_int, default=2, help="physics threads (default 2)")
    parser.add_argument("--sensors", choices=("ideal", "nao-like"), default="ideal",
                        help="what a feedback controller's sensors see (nao-like: noise and a one-cycle delay; "
                             "docs/feedback.md); default ideal")
    parser.add_argument("--force", action="store_true", help="overwrite an existing DIR/robustness.json")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    import time

    from nao_cpg_env import robustness as rb
    from optimizers.commands import UserError

    out = args.out / "robustness.json"
    if out.exists() and not args.force:
        raise UserError(f"{out} exists; give another --out or --force to overwrite it")
    names = None if args.conditions is None else [n.strip() for n in args.conditions.split(",") if n.strip()]
    rb.select_conditions(names)  # bad names fail before any work
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.envs.closed_loop import SENSOR_SETTINGS

    if args.residual is not None:
        spec, label = _residual_spec(args.residual, args.gait), args.residual
    else:
        spec, label = read_controller(args.controller, args.gait), str(args.controller)
    start = time.perf_counter()
    payload = rb.run_controller(spec, conditions=names, sensors=SENSOR_SETTINGS[args.sensors],
                                seeds=rb.DEFAULT_SEEDS if args.seeds is None else args.seeds,
                                base_seed=rb.BASE_SEED if args.base_seed is None else args.base_seed,
                                n_cycles=rb.N_CYCLES if args.cycles is None else args.cycles, workers=args.workers,
                                progress=None if args.quiet else (lambda m: print(m, flush=True)))
    payload["controller"] = label
    if spec.closed_loop:
        payload["sensors"] = args.sensors
    payload["wall_time_s"] = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    from nao_cpg_env.jsonio import write_json

    write_json(out, payload)
    md = rb.table_markdown(payload)
    (args.out / "robustness.md").write_text(md)
    rb.plot_success(payload, args.out / "robustness.png")
    print(md)
    print(f"wrote {out}, robustness.md, robustness.png ({payload['wall_time_s']:.1f} s)")
    return 0


def _residual_spec(ref: str, gait: str | None):
    from optimizers.commands import UserError

    try:
        from optimizers.rl import load_policy, residual_spec, shipped_residual_model
    except ImportError as err:  # torch / SB3 missing
        raise UserError(f"--residual needs the rl extra (pip install -e '.[rl]'): {err}") from err
    path = shipped_residual_model(gait or "straight") if ref == "shipped" else Path(ref)
    spec = residual_spec(load_policy(path))
    if gait is not None and spec.gait != gait:
        raise UserError(f"{path} is a {spec.gait!r} policy, not a {gait!r} one")
    return spec
