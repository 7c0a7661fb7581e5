"""Sweeps: optimizer settings points (a grid and/or a list) run over seeds as jobs."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from nao_cpg_env import paper

from . import registry
from .jobs import job_settings, objective_keys
from .staging import N_STAGES
from .tracing import evaluations_to_reach

#: Keys of a sweep point that are not optimizer settings.
RUN_KEYS: tuple[str, ...] = ("optimizer", "evaluations")
SWEEP_KEYS: tuple[str, ...] = ("name", "gait", "reference", "optimizer", "evaluations", "seeds", "fitness", "phase",
                               "objective", "period_fit", "grid", "list", "backend", "workers", "address", "out")


def sweep_points(config: dict[str, Any]) -> list[dict[str, Any]]:
    """The settings points of a sweep config: the cartesian product of ``grid`` (a mapping of
    key -> list of values) and/or the entries of ``list`` (mappings), each completed with the
    config's ``optimizer`` and ``evaluations`` unless the point sets them."""
    import itertools

    if not isinstance(config, dict):
        raise ValueError("a sweep config must be a mapping")
    unknown = sorted(set(config) - set(SWEEP_KEYS))
    if unknown:
        raise ValueError(f"sweep config has unknown key(s) {unknown}; known: {list(SWEEP_KEYS)}")
    points: list[dict[str, Any]] = []
    grid = config.get("grid") or {}
    if not isinstance(grid, dict):
        raise ValueError("sweep 'grid' must map each setting to a list of values")
    if grid:
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"sweep grid entry {key!r} must be a non-empty list, got {values!r}")
        keys = list(grid)
        points += [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]
    listed = config.get("list") or []
    if not isinstance(listed, list) or not all(isinstance(p, dict) for p in listed):
        raise ValueError("sweep 'list' must be a list of mappings (one per settings point)")
    points += [dict(p) for p in listed]
    if not points:
        points = [{}]
    out = []
    for p in points:
        p = {"optimizer": config.get("optimizer"), "evaluations": config.get("evaluations"), **p}
        if p["optimizer"] is None:
            raise ValueError(f"sweep point {p} names no optimizer (set 'optimizer' in the config or the point)")
        registry.split_plan(p["optimizer"])
        if p["evaluations"] is None or int(p["evaluations"]) < 1:
            raise ValueError(f"sweep point {p} has no positive 'evaluations' budget")
        out.append(p)
    return out


def point_label(point: dict[str, Any]) -> str:
    """``"cmaes sigma0=0.1 population=20 (20000 ev)"``."""
    extra = " ".join(f"{k}={v}" for k, v in point.items() if k not in RUN_KEYS)
    return f"{point['optimizer']}{' ' + extra if extra else ''} ({point['evaluations']} ev)"


def sweep_jobs(config: dict[str, Any], out_dir: Path) -> list[dict[str, Any]]:
    """One job per settings point and seed (validated up front: bad settings fail before any run)."""
    seeds = config.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
        raise ValueError(f"sweep 'seeds' must be a non-empty list of integers, got {seeds!r}")
    objective = objective_keys(config.get("objective", "window"), config.get("period_fit", "term"))
    jobs = []
    for i, p in enumerate(sweep_points(config)):
        overrides = {k: v for k, v in p.items() if k not in RUN_KEYS}
        job_settings(p["optimizer"], int(p["evaluations"]), overrides)  # validates
        for s in seeds:
            jobs.append({"optimizer": p["optimizer"], "seed": int(s), "gait": config.get("gait", "straight"),
                         "reference": config.get("reference"), "evaluations": int(p["evaluations"]),
                         "fitness": config.get("fitness", "fit"), "phase": config.get("phase", "free"),
                         "overrides": overrides, "label": point_label(p), "point": p, **objective,
                         "out": str(Path(out_dir) / "runs" / f"point_{i:03d}" / f"seed_{s}")})
    return jobs


def sweep_rows(records: Sequence[dict[str, Any]], points: Sequence[dict[str, Any]],
               thresholds: Sequence[float] = paper.STAGE_ERRORS) -> list[dict[str, Any]]:
    """One CSV row per run: the point's settings, seed, final and per-stage errors, evaluations
    to the paper's error per stage (empty when never), evaluations used and seconds."""
    keys: list[str] = []
    for p in points:
        keys += [k for k in p if k not in keys]
    rows = []
    for r in records:
        point = r.get("point", {})
        row = {"label": r["label"], "seed": r["seed"], **{k: point.get(k) for k in keys},
               "final_error": r["final_error"]}
        row.update({f"stage{k + 1}_error": r["stage_errors"][k] for k in range(N_STAGES)})
        row.update({f"stage{k + 1}_evals_to_paper": evaluations_to_reach(r["curves"][k], thresholds[k])
                    for k in range(N_STAGES)})
        row.update({"evaluations_used": r["evaluations"], "seconds": r["seconds"]})
        rows.append(row)
    return rows
