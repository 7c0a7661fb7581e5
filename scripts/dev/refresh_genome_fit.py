"""Recompute the ``fit`` record (both objectives, the cycle objective's terms) of genome files in place.

    python scripts/dev/refresh_genome_fit.py assets/genomes/straight.json assets/genomes/circular.json [--check] [--retime]

The genome itself is not touched; prints the old and new figures and writes them as JSON
(``--json``, default ``results/refresh_genome_fit.json``). ``--check`` only reports.
``--retime`` also reports each genome retimed to the reference period (:func:`nao_cpg_env.fit.retime`,
not written back); where that needs a time constant beyond its bounds, the figures of the same
time scaling with the bounds lifted are reported as such.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from nao_cpg_env.fit import fit_record, load_periodic_reference, retime
from nao_cpg_env.genomes import genome_record, read_genome, write_genome
from nao_cpg_env.networks import paper_network

KEYS = ("window_error", "orbit_error", "orbit_shape_error", "period", "period_term", "amplitude_term", "settled")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--check", action="store_true", help="report only, write nothing back")
    p.add_argument("--retime", action="store_true", help="also report the genomes retimed to the reference period")
    p.add_argument("--write-retimed", type=Path, default=None, metavar="DIR",
                   help="with --retime: write each retimed genome (inside its bounds) as DIR/<name>_retimed.json")
    p.add_argument("--json", type=Path, default=Path("results/refresh_genome_fit.json"))
    args = p.parse_args(argv)
    report = {}
    for path in args.files:
        record = json.loads(path.read_text())
        gait = record.get("gait")
        if gait is None:
            raise SystemExit(f"{path}: no 'gait' in the genome file")
        net = paper_network(gait)
        genome = read_genome(path, net)
        ref = load_periodic_reference(gait)
        new = fit_record(net, genome, ref)
        old = record.get("fit") or {}
        report[str(path)] = {"old": {k: old.get(k) for k in KEYS}, "new": {k: new.get(k) for k in KEYS}}
        print(path)
        for k in KEYS:
            print(f"  {k:18s} {old.get(k)!s:>24}  ->  {new.get(k)!s}")
        if args.retime:
            try:
                retimed_genome, rec = retime(net, genome, ref)
                report[str(path)]["retimed"] = dict(rec, bounds_lifted=False)
                if args.write_retimed is not None:
                    extra = {k: record[k] for k in ("gait", "seed") if k in record}
                    out = write_genome(args.write_retimed / f"{path.stem}_retimed.json",
                                       genome_record(net, retimed_genome, **extra, retime=rec,
                                                     command=f"fit.retime of {path}"))
                    print(f"  wrote {out}")
            except ValueError as err:  # the same scaling with the bounds lifted, reported as such
                _, rec = retime(net, genome, ref, check_bounds=False)
                report[str(path)]["retimed"] = dict(rec, bounds_lifted=True, error=str(err))
            rt = report[str(path)]["retimed"]
            print(f"  retimed x{rt['factor']:.5f}{' (bounds lifted: ' + rt['error'] + ')' if rt['bounds_lifted'] else ''}")
            for k in KEYS:
                print(f"  {k:18s} {rt['after'].get(k)!s}")
        if not args.check:
            record["fit"] = new
            write_genome(path, record)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
