"""Optimizers for CPG genomes: the paper's staged GA (DEAP), CMA-ES (pycma) and RL helpers."""
