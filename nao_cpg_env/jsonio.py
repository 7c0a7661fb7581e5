"""JSON output shared by every writer of results: numpy arrays and scalars as plain lists and numbers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(obj: Any) -> Any:
    """``json.dumps``'s ``default``: numpy arrays as lists, numpy scalars as Python numbers."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def write_json(path: str | Path, payload: Any) -> None:
    """``payload`` as indented JSON in ``path`` (folders made), newline-terminated, written
    atomically (:func:`nao_cpg_env.atomic.atomic_write`: a failure leaves the old file)."""
    from nao_cpg_env.atomic import atomic_write

    atomic_write(path, json.dumps(payload, indent=2, default=jsonable) + "\n")
