"""Reference gaits: generator (LIPM + ZMP preview control + leg IK), loader and harmonic analysis.

``load_reference("straight" | "circular" | "straight_measured" | "circular_measured" | path, dt=None)``
returns a :class:`Reference`. The generator is :func:`generate_walk` with :class:`GaitParams`
(``GAIT_PARAMS["straight"]``, ``GAIT_PARAMS["circular"]``); :mod:`nao_cpg_env.reference.recipe`
builds the shipped CSVs (``python scripts/build/make_reference.py``).
"""

from ..paper import GAITS
from .generator import GAIT_PARAMS, GaitParams, Walk, generate_walk
from .loader import JOINT_RANGE_MARGIN, PERIOD_RANGE, Reference, check_period, load_reference

__all__ = ["GAITS", "GAIT_PARAMS", "GaitParams", "Walk", "generate_walk", "Reference", "load_reference",
           "check_period", "PERIOD_RANGE", "JOINT_RANGE_MARGIN"]
