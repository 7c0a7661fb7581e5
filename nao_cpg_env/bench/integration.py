"""How far the default CPG integration is from the Matsuoka ODE (docs/cpg.md, "Integration accuracy").

For a seeded sample of in-bounds, non-diverging genomes (uniform in the bounds), the shipped
genomes and the tau1 families of the issue (every tau1 at one value, W >= 0), the largest
per-joint relative error over 10-60 s, at the same times, of each integration setting against
a converged Heun integration (1e-4 s steps). Prints a table; writes JSON (default
``results/integration_accuracy.json``).

    python scripts/bench/integration_accuracy.py            # 200 genomes, seed 0
    python scripts/bench/integration_accuracy.py --n 50     # quicker
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from nao_cpg_env.cpg import MAX_STEP, MAX_STEP_PER_TAU, MAX_SUBSTEPS, accuracy
from nao_cpg_env.genomes import read_genome
from nao_cpg_env.networks import paper_network
from nao_cpg_env.paths import asset_path
from nao_cpg_env.paper import GAITS


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="sampled genomes (default 200)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--network", default="straight", choices=GAITS)
    ap.add_argument("--substeps", default="auto,1,2,4,8,16", help="settings compared (comma list; 'auto' = default)")
    ap.add_argument("--family-n", type=int, default=40, help="genomes per tau1 family (0: skip)")
    ap.add_argument("--genome", action="append", default=[], help="genome file(s) to check (default: the shipped ones)")
    ap.add_argument("--out", type=Path, default=Path("results") / "integration_accuracy.json")
    args = ap.parse_args(argv)
    settings = [s if s == "auto" else int(s) for s in args.substeps.split(",")]
    net = paper_network(args.network)
    result = {"rule": {"max_step": MAX_STEP, "max_step_per_tau": MAX_STEP_PER_TAU, "max_substeps": MAX_SUBSTEPS},
              "reference_substeps": accuracy.REFERENCE_SUBSTEPS, "window": list(accuracy.WINDOW),
              "network": args.network, "seed": args.seed, "groups": {}}

    def run(label: str, network, genomes) -> None:
        res = accuracy.integration_errors(network, genomes, settings)
        params = network.decode(genomes, check_bounds=False)
        res["tau1_min"] = params.tau1.min(axis=1).tolist()
        res["tau2_min"] = params.tau2.min(axis=1).tolist()
        res["summary"] = {k: accuracy.summarise(v) for k, v in res["errors"].items()}
        res["summary"]["reference_vs_half_step"] = accuracy.summarise(res["reference_vs_half_step"])
        result["groups"][label] = res
        print(f"\n{label}: {res['n']} genomes, auto substeps {np.min(res['auto_substeps'])}-{np.max(res['auto_substeps'])} "
              f"(mean {np.mean(res['auto_substeps']):.2f})")
        for key, s in res["summary"].items():
            print(f"  {key:>24}: median {s['median']:.2e}  p95 {s['p95']:.2e}  max {s['max']:.2e}  "
                  f"<= 1 %: {100 * s['share_le_1pct']:.0f} %")

    run(f"uniform_{args.network}", net, accuracy.sample_genomes(net, args.n, seed=args.seed))
    for tau1 in (0.05, 0.1, 0.2, 0.5) if args.family_n else ():
        run(f"tau1_{tau1:g}", net, accuracy.tau1_family(net, tau1, args.family_n, seed=args.seed))
    files = args.genome or [str(p) for p in sorted(asset_path("genomes").glob("*.json"))]
    for path in files:
        data = json.loads(Path(path).read_text())
        gait = data.get("topology", data.get("gait"))  # a genome file, or an optimizer's result.json
        if gait not in GAITS:
            raise SystemExit(f"{path}: names no gait of {', '.join(GAITS)} ('topology' or 'gait'), got {gait!r}")
        genome = read_genome(path, gait)
        run(f"genome:{Path(path).parent.name}/{Path(path).name}", paper_network(gait), genome[None, :])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"\nwrote {args.out}")
    return 0
