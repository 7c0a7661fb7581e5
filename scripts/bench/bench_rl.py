"""Benchmark RL training steps per second against the bare env (optimizers.bench.rl)."""


from optimizers.bench.rl import main

main()
