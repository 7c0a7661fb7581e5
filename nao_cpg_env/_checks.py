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
