"""Benchmarks of the CPG, the model and the environments (run them from ``scripts/bench/``)."""
