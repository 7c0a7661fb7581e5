"""The shipped hyperparameter and sweep files (``configs/`` in a checkout, package data in a wheel)."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def config_file(name: str) -> Path:
    """Path of a shipped config (``ppo.yaml``, ``sweep_ga.yaml``, ...); ``FileNotFoundError`` naming it."""
    for root in (_HERE / "configs", _HERE.parent / "configs"):
        if (root / name).is_file():
            return root / name
    raise FileNotFoundError(f"config {name!r} not found under {_HERE / 'configs'} or {_HERE.parent / 'configs'}")
