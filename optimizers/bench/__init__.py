"""Benchmarks of the optimizers and the RL training (run them from ``scripts/bench/``)."""
