"""How much of a stage's spread over seeds is that stage's own search? Rerun one stage of a
finished straight run, everything before it fixed, over many GA seeds and variants.

    python scripts/stage_spread.py --result results/reproduce/straight/seed_0/result.json --stage 4 \
        --seeds 0 1 2 3 4 5 --variant binary --variant gray --variant pressure=1.5 --variant generations=100 \
        --json results/stage_spread_s4.json

A variant is ``binary`` (the default GA), ``gray`` (Gray-coded genes), ``per-chromosome``
(the other mutation reading) or ``KEY=VALUE`` over ``GASettings`` fields (``pressure`` means
``selective_pressure``), several joined with ``,``. The stage starts from the run's genome and
reference shift (stage 1 searches its shift afresh). Prints per variant the stage error of every
seed, and writes them as JSON with the history at generations 0, 50, 100, 200, ... .
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def parse_variant(text: str) -> dict:
    """``"gray,pressure=1.5"`` -> GASettings keywords."""
    from optimizers.ga import GASettings

    names = {f.name for f in fields(GASettings)}
    out: dict = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        if part in ("binary", "gray"):
            out["coding"] = part
        elif part in ("per-gene", "per-chromosome", "per-bit"):
            out["mutation_mode"] = part
        elif "=" in part:
            key, value = part.split("=", 1)
            key = {"pressure": "selective_pressure"}.get(key, key)
            if key not in names:
                raise SystemExit(f"variant {text!r}: {key!r} is not a GA setting ({sorted(names)})")
            out[key] = type(getattr(GASettings(), key) or 0.0)(float(value)) if key != "coding" else value
        else:
            raise SystemExit(f"variant {text!r}: {part!r} is not binary, gray, a mutation reading or KEY=VALUE")
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--result", type=Path, required=True, help="result.json of a finished straight run")
    ap.add_argument("--stage", type=int, choices=range(1, 6), required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(6)))
    ap.add_argument("--variant", action="append", default=None, help="GA variant (repeatable); default: binary")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    from nao_cpg_env.cpg import paper_network
    from optimizers.backends import make_backend
    from optimizers.fitness import FitWindow, load_periodic_reference
    from optimizers.ga import GASettings, GAStageOptimiser
    from optimizers.results import load_genome
    from optimizers.staging import StagedRun, stage_plans

    if not args.result.is_file():
        raise SystemExit(f"--result: no file at {args.result}")
    run = json.loads(args.result.read_text())
    if run.get("gait") != "straight" or run.get("plan", "staged") != "staged":
        raise SystemExit(f"{args.result} is not a staged straight run")
    net = paper_network("straight")
    genome = load_genome(net, args.result)
    shift = float(run["stages"][0]["shift"])
    window = FitWindow.build(net, load_periodic_reference(run["reference"]["source"]))
    plan = stage_plans(net)[args.stage - 1]
    report = {"result": str(args.result), "stage": args.stage, "seeds": args.seeds,
              "original_error": float(run["stages"][args.stage - 1]["relative_error"]), "variants": {}}
    with make_backend("serial") as pool:
        for text in args.variant or ["binary"]:
            settings = GASettings(**parse_variant(text))
            errors, histories, t0 = [], [], time.perf_counter()
            for seed in args.seeds:
                staged = StagedRun(net, window, genome, [plan], GAStageOptimiser(settings, pool, progress=False), seed,
                                   None, phase_search=args.stage == 1, shift=shift)
                _, res = staged.run()
                errors.append(float(res[0].relative_error))
                h = res[0].history
                histories.append({g: float(h[g]) for g in sorted({0, 50, 100, 200, 300, 400, len(h) - 1}) if g < len(h)})
            e = 100 * np.array(errors)
            report["variants"][text] = {"settings": settings.to_dict(), "errors": errors, "history": histories,
                                        "mean": float(e.mean() / 100), "max": float(e.max() / 100),
                                        "seconds": time.perf_counter() - t0}
            print(f"stage {args.stage}, {text:24s}: " + " ".join(f"{v:5.1f}" for v in e)
                  + f" %  mean {e.mean():.1f}, max {e.max():.1f}  ({time.perf_counter() - t0:.0f} s)", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return report


if __name__ == "__main__":
    main()
