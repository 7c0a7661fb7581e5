"""Input checks shared by the envs and the population evaluator."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray


def real_array(values: Any, what: str) -> NDArray[np.float64]:
    """``values`` as a float64 array; ``ValueError`` naming the index of a complex entry
    (numpy would drop its imaginary part with only a ``ComplexWarning``)."""
    a = np.asarray(values)
    if np.iscomplexobj(a):
        nonzero = np.flatnonzero(np.imag(a).reshape(-1) != 0)
        i = int(nonzero[0]) if nonzero.size else 0
        raise ValueError(f"{what} must be real numbers, got the complex value {complex(a.reshape(-1)[i])} at index {i}")
    return np.asarray(a, dtype=np.float64)


def whole_steps(total: float, step: float, what: str, of: str, allow_zero: bool = False) -> int:
    """``total / step`` as a whole number (>= 1, or >= 0 with ``allow_zero``); ``ValueError`` naming ``what`` otherwise."""
    if not (np.isfinite(total) and np.isfinite(step) and step > 0):
        raise ValueError(f"{what} ({total}) and {of} ({step}) must be positive finite numbers")
    n = int(round(total / step))
    if n < (0 if allow_zero else 1) or abs(n * step - total) > 1e-9:
        raise ValueError(f"{what} ({total}) must be a whole number (>= {0 if allow_zero else 1}) of {of} ({step})")
    return n
