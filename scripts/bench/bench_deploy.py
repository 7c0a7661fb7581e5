"""Time the NAO deployment's control loop (nao_cpg_env.bench.deploy): prints and writes results/bench_deploy.json."""

from nao_cpg_env.bench.deploy import main

main()
