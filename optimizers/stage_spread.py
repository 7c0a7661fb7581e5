"""How much of a stage's spread over seeds is that stage's own search? Rerun stages of a
finished straight run, each alone with everything before it fixed, over many seeds and variants.

    python scripts/stage_spread.py --result results/reproduce/straight/seed_0/result.json --stage 4 \
        --seeds 0 1 2 3 4 5 --variant binary --variant gray --variant pressure=1.5 --variant generations=100 \
        --json results/stage_spread_s4.json

A variant is ``binary`` (the default GA), ``gray`` (Gray-coded genes), ``per-chromosome``
(the other mutation reading) or ``KEY=VALUE`` over ``GASettings`` fields (``pressure`` means
``selective_pressure``), several joined with ``,``; or ``cmaes`` / ``cmaes-ipop`` (pycma's
defaults, no restarts / IPOP restarts) at the default GA's evaluations. Each stage starts from
the run's genome and reference shift (stage 1 searches its shift afresh). Prints per stage and
variant the error of every seed and how many are at or below the paper's figure, and writes
them as JSON with the history at generations 0, 50, 100, 200, ... (GA variants).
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


CMAES_VARIANTS: dict[str, str] = {"cmaes": "none", "cmaes-ipop": "ipop"}


def stage_optimiser(text: str, pool):
    """(the optimiser of variant ``text``, its settings as a dict)."""
    from optimizers.ga import GASettings, GAStageOptimiser

    if text in CMAES_VARIANTS:
        from optimizers.cmaes import CMAESSettings, CMAESStageOptimiser

        settings = CMAESSettings(evaluations=GASettings().evaluations, restarts=CMAES_VARIANTS[text])
        return CMAESStageOptimiser(settings, pool, progress=False), settings.to_dict()
    settings = GASettings(**parse_variant(text))
    return GAStageOptimiser(settings, pool, progress=False), settings.to_dict()


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--result", type=Path, required=True, help="result.json of a finished straight run")
    ap.add_argument("--stage", type=int, nargs="+", choices=range(1, 6), required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(6)))
    ap.add_argument("--variant", action="append", default=None, help="GA variant or cmaes / cmaes-ipop (repeatable); default: binary")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    from nao_cpg_env import paper
    from nao_cpg_env.cpg import paper_network
    from optimizers.backends import make_backend
    from optimizers.results import load_genome, result_window, write_json
    from optimizers.staging import StagedRun, stage_plans

    if not args.result.is_file():
        raise SystemExit(f"--result: no file at {args.result}")
    run = json.loads(args.result.read_text())
    if run.get("gait") != "straight" or run.get("plan", "staged") != "staged":
        raise SystemExit(f"{args.result} is not a staged straight run")
    variants = args.variant or ["binary"]
    for text in variants:
        if text not in CMAES_VARIANTS:
            parse_variant(text)  # fail before any stage runs
    net = paper_network("straight")
    genome = load_genome(net, args.result)
    shift = float(run["stages"][0]["shift"])
    window = result_window(net, run)  # the run's own
    report = {"result": str(args.result), "seeds": args.seeds, "stages": {}}
    plans = stage_plans(net)
    with make_backend("serial") as pool:
        for stage in args.stage:
            plan = plans[stage - 1]
            target = paper.STAGE_ERRORS[stage - 1]
            entry = report["stages"][str(stage)] = {
                "paper": target, "original_error": float(run["stages"][stage - 1]["relative_error"]), "variants": {}}
            for text in variants:
                optimiser, settings = stage_optimiser(text, pool)
                errors, histories, t0 = [], [], time.perf_counter()
                for seed in args.seeds:
                    staged = StagedRun(net, window, genome, [plan], optimiser, seed, None,
                                       phase_search=stage == 1, shift=shift)
                    try:
                        _, res = staged.run()
                    except ValueError as exc:  # e.g. a variant whose best genome diverges: a failed run, not a lost sweep
                        print(f"stage {stage}, {text}, seed {seed}: {exc}", flush=True)
                        errors.append(float("inf"))
                        histories.append({})
                        continue
                    errors.append(float(res[0].relative_error))
                    h = res[0].history
                    if text not in CMAES_VARIANTS:
                        histories.append({g: float(h[g]) for g in sorted({0, 50, 100, 200, 300, 400, len(h) - 1}) if g < len(h)})
                e = np.array(errors)
                hits = int(np.sum(e <= target))
                finite = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731  (a failed run: null in JSON)
                entry["variants"][text] = {"settings": settings, "errors": [finite(v) for v in e], "history": histories,
                                           "mean": finite(e.mean()), "median": finite(np.median(e)), "min": finite(e.min()),
                                           "max": finite(e.max()), "at_or_below_paper": hits,
                                           "seconds": time.perf_counter() - t0}
                print(f"stage {stage}, {text:24s}: " + " ".join(f"{v:5.1f}" for v in 100 * e)
                      + f" %  mean {100 * e.mean():.1f}, best {100 * e.min():.1f}; <= paper {100 * target:.1f} %: "
                      f"{hits}/{e.size}  ({time.perf_counter() - t0:.0f} s)", flush=True)
                if args.json:  # after every variant: a long sweep keeps what it has measured
                    write_json(args.json, report)
    if args.json:
        print(f"wrote {args.json}")
    return report


if __name__ == "__main__":
    main()
