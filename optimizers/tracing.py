"""Convergence traces of a budget-matched run: what the optimizer's best was after every batch.

A :class:`TracingBackend` wraps any backend and records, after every batch an optimizer
evaluates, the best objective so far and (for a joint run) that genome's error per scored joint;
:func:`stage_curves` turns a run's trace into every stage's best error against the run's
cumulative evaluations, for staged and joint runs alike.
"""

from __future__ import annotations

import json
import math
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from .staging import N_STAGES


class TracingBackend:
    """Wraps a backend; after every batch records, per objective (= per stage), the cumulative
    evaluations, the best objective so far and, for a joint (all-genes) objective, the error per
    joint of that best genome (at its own best shift when the objective searches the shift).
    Records live in the calling process, whatever the wrapped backend."""

    def __init__(self, backend):
        self.backend = backend
        self.workers = getattr(backend, "workers", 1)
        self.segments: list[dict[str, Any]] = []
        self._objective = None

    def map_rows(self, objective, rows: NDArray) -> NDArray:
        values = np.asarray(self.backend.map_rows(objective, rows), dtype=float).reshape(-1)
        if objective is not self._objective:
            self._objective = objective
            self.segments.append({"stage": objective.stage, "joints": [int(j) for j in objective.joints],
                                  "evaluations": [], "best": [], "best_per_joint": [], "_best": math.inf, "_n": 0})
        seg = self.segments[-1]
        seg["_n"] += int(values.size)
        if values.size:
            key = np.where(np.isnan(values), np.inf, values)
            i = int(np.argmin(key))
            if key[i] < seg["_best"] or not seg["best"]:
                seg["_best"] = float(key[i])
                # a stage's own objective is its error; only a joint run needs the split by joint
                per_joint = _per_joint(objective, rows[i : i + 1]) if objective.stage is None else []
            else:
                per_joint = seg["best_per_joint"][-1]
            seg["evaluations"].append(seg["_n"])
            seg["best"].append(seg["_best"])
            seg["best_per_joint"].append(per_joint)
        return values

    def close(self) -> None:
        self.backend.close()

    def snapshot(self) -> list[dict[str, Any]]:
        """The segments with their bookkeeping, as plain data (for a checkpoint)."""
        return json.loads(json.dumps(self.segments))

    def restore(self, segments: list[dict[str, Any]], objective) -> None:
        """Continue from :meth:`snapshot`'s ``segments``, the last one being ``objective``'s."""
        self.segments = json.loads(json.dumps(segments))
        self._objective = objective

    def trace(self) -> list[dict[str, Any]]:
        """The segments without their bookkeeping fields."""
        return [{k: v for k, v in s.items() if not k.startswith("_")} for s in self.segments]


class TracedStageOptimizer:
    """A stage optimizer whose checkpointed state also holds its :class:`TracingBackend`'s
    segments, so that a resumed run's convergence trace equals an uninterrupted run's."""

    def __init__(self, inner, tracer: TracingBackend):
        self.inner, self.tracer = inner, tracer
        self.label = getattr(inner, "label", type(inner).__name__)

    def __call__(self, objective, rng, state, on_step):
        if isinstance(state, dict) and set(state) == {"optimizer_state", "trace"}:
            self.tracer.restore(state["trace"], objective)
            state = state["optimizer_state"]

        def step(optimizer_state) -> None:
            on_step({"optimizer_state": optimizer_state, "trace": self.tracer.snapshot()})

        return self.inner(objective, rng, state, step)

    @property
    def last_report(self):
        return getattr(self.inner, "last_report", None)


def _per_joint(objective, row: NDArray) -> list[float]:
    try:
        if getattr(objective, "search_shift", False):
            shifts, _ = objective.best_shifts(row)
            err = objective.per_joint(row, shift=float(shifts[0]))[0]
        else:
            err = objective.per_joint(row)[0]
    except (AttributeError, TypeError):  # an objective without per-joint errors
        return []
    return [float(e) for e in err]


def stage_curves(trace: Sequence[dict[str, Any]], stage_joints: Sequence[Sequence[int]]) -> list[dict[str, list]]:
    """Per stage k (1..5): ``{"evaluations": [...], "error": [...]}``, the stage's error of the
    best genome so far against the run's cumulative evaluations. A staged run's stage k is its
    k-th segment (offset by the evaluations of the earlier stages); a joint run's single segment
    gives every stage, as the mean error over that stage's joints of its best genome so far."""
    curves: list[dict[str, list]] = [{"evaluations": [], "error": []} for _ in range(N_STAGES)]
    offset = 0
    filled = False
    for seg in trace:
        evals = [offset + e for e in seg["evaluations"]]
        if seg["stage"] is not None:
            if 1 <= int(seg["stage"]) <= N_STAGES:  # (any later non-fit stage is not a fit curve)
                filled = True
                k = int(seg["stage"]) - 1
                curves[k] = {"evaluations": evals, "error": [float(b) for b in seg["best"]]}
        elif not filled:
            filled = True  # a joint run's first segment gives every stage; later ones are no fit
            cols = {j: c for c, j in enumerate(seg["joints"])}
            for k, joints in enumerate(stage_joints):
                if not all(j in cols for j in joints) or not seg["best_per_joint"] or not seg["best_per_joint"][0]:
                    continue
                err = [float(np.mean([pj[cols[j]] for j in joints])) for pj in seg["best_per_joint"]]
                # the stage's error of the overall best genome: it can rise when the overall best moves
                curves[k] = {"evaluations": evals, "error": err}
        offset = evals[-1] if evals else offset
    return curves


def evaluations_to_reach(curve: dict[str, list], threshold: float) -> int | None:
    """First cumulative evaluation count at which ``curve``'s error is <= ``threshold`` (None: never)."""
    for e, err in zip(curve["evaluations"], curve["error"]):
        if err <= threshold:
            return int(e)
    return None
