"""Locate the packaged data files (``assets/`` in the source tree, ``nao_cpg_env/assets`` in a wheel):
:func:`asset_path`, also importable as ``nao_cpg_env.asset_path``."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def asset_path(*parts: str) -> Path:
    """Path of a file under the assets folder; raises ``FileNotFoundError`` naming it."""
    for root in (_HERE / "assets", _HERE.parent / "assets"):
        candidate = root.joinpath(*parts)
        if candidate.exists():
            return candidate
    raise FileNotFoundError(f"asset {'/'.join(parts)!r} not found under {_HERE / 'assets'} or {_HERE.parent / 'assets'}")
