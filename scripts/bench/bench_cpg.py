"""Benchmark the batched CPG integration (nao_cpg_env.bench.cpg): prints and writes results/bench_cpg.json."""

from pathlib import Path

from nao_cpg_env.bench.cpg import main

main(c_source=Path(__file__).resolve().with_name("bench_cpg_ref.c"))
