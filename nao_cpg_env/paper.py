"""Figures and settings of the reproduced paper, defined once.

Zhang, Tang, Zhang, Yang, Shao, "Optimized Central Pattern Generator Network for
NAO Humanoid Walking Control", IEEE ROBIO 2013, pp. 1486-1490.
"""

from __future__ import annotations

#: The paper's two gaits (Sec. IV): the names every env, reference, fit and command accepts.
GAITS: tuple[str, ...] = ("straight", "circular")
#: Gait cycle (two steps) of both gaits, seconds (Sec. IV).
GAIT_PERIOD: float = 3.0
#: Straight walking: forward progress per gait cycle, metres (Sec. IV).
FORWARD_PER_CYCLE: float = 0.04
#: Circular walking: turning per step, radians (Sec. IV; NAOqi's default StepTheta).
YAW_PER_STEP: float = 0.349

#: Relative error reported after each of the five GA stages, straight walking (Sec. III).
STAGE_ERRORS: tuple[float, ...] = (0.075, 0.044, 0.067, 0.045, 0.052)
#: What each stage optimizes (Sec. III).
STAGE_NAMES: tuple[str, ...] = (
    "hip pitches", "left knee + ankle", "right knee + ankle", "left hip roll", "right hip roll",
)
#: Fit window of Fig. 5 / Fig. 6, seconds of CPG simulation.
FIT_WINDOW: tuple[float, float] = (10.0, 15.0)

#: Genetic-algorithm settings (Sec. III, Sheffield GA toolbox).
GA_POPULATION: int = 200
GA_GENERATIONS: int = 500
GA_BITS_PER_GENE: int = 10
GA_GENERATION_GAP: float = 0.9
GA_MUTATION_RATE: float = 0.5
GA_CROSSOVER_RATE: float = 0.7
