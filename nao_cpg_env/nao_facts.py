"""The published NAO H25 V5 facts shipped in ``assets/nao/``, read once.

``nao_h25_v50.json`` (links, joints: frames, axes, limits, efforts) and
``model_params.json`` (foot outline, motors, servo, contact) are the sources the
MJCF generator ``scripts/build_model.py`` builds the model from; code that needs
one of their numbers without the physics model (e.g. the leg IK) reads it here,
so every NAO dimension has one source. See ``assets/nao/README.md``.
"""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Any

from nao_cpg_env.paths import asset_path


@lru_cache(maxsize=None)
def _read(name: str) -> dict[str, Any]:
    path = asset_path("nao", name)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None


def joint_fact(name: str) -> dict[str, Any]:
    """The facts-table entry of one joint (``xyz``, ``axis``, ``lower``, ``upper``, ``effort``, ...)."""
    joints = {j["name"]: j for j in _read("nao_h25_v50.json")["joints"]}
    if name not in joints:
        raise ValueError(f"nao_h25_v50.json lists no joint {name!r}")
    return dict(joints[name])


def joint_velocity_limit(name: str) -> float:
    """The published velocity limit of one joint, rad/s (the URDF ``velocity`` entry)."""
    fact = joint_fact(name)
    if "velocity" not in fact:
        raise ValueError(f"nao_h25_v50.json gives no velocity limit for joint {name!r}")
    return float(fact["velocity"])


def foot_outline() -> dict[str, float]:
    """The published sole outline relative to the ankle frame, m (``x_min``, ``x_max``, ``left_y_min``,
    ``left_y_max``, ``width``, ``sole_below_ankle``)."""
    outline = _read("model_params.json").get("foot_outline")
    if outline is None:
        raise ValueError("model_params.json has no 'foot_outline' entry")
    return {k: float(v) for k, v in outline.items() if not k.startswith("_")}
