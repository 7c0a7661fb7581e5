"""Summaries of budget-matched runs: medians and quartiles per optimizer, evaluations to the
paper's error, and the Markdown table."""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numpy as np

from nao_cpg_env import paper

from .staging import N_STAGES
from .tracing import evaluations_to_reach


def _quartiles(values: Iterable[float]) -> tuple[float | None, list[float] | None]:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return None, None
    q25, q50, q75 = np.percentile(v, [25, 50, 75])
    return float(q50), [float(q25), float(q75)]


def median_reach(values: Sequence[int | None]) -> int | None:
    """Median of evaluations-to-threshold where an unreached run counts as never (None when
    fewer than half the runs reached it)."""
    v = np.array([math.inf if x is None else float(x) for x in values])
    if v.size == 0:
        return None
    m = float(np.median(v))
    return None if not math.isfinite(m) else int(round(m))


def summarise_runs(records: Sequence[dict[str, Any]], thresholds: Sequence[float] = paper.STAGE_ERRORS) -> dict[str, Any]:
    """Per optimizer (in first-seen order): final error median / IQR, per-stage error median / IQR,
    evaluations to the paper's error per stage (median over seeds, None unless at least half
    reached it, plus each seed's), seconds and evaluations."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault(r["label"], []).append(r)
    out: dict[str, Any] = {}
    for label, runs in groups.items():
        runs = sorted(runs, key=lambda r: r["seed"])
        med, iqr = _quartiles(r["final_error"] for r in runs)
        stage_med, stage_iqr, reach, reach_seeds = [], [], [], []
        for k in range(N_STAGES):
            m, q = _quartiles(r["stage_errors"][k] for r in runs)
            stage_med.append(m)
            stage_iqr.append(q)
            per_seed = [evaluations_to_reach(r["curves"][k], thresholds[k]) for r in runs]
            reach_seeds.append(per_seed)
            reach.append(median_reach(per_seed))
        sec_med, sec_iqr = _quartiles(r["seconds"] for r in runs)
        fits = [r.get("fit") or {} for r in runs]
        orbit_med, orbit_iqr = _quartiles(f["orbit_error"] for f in fits if f.get("orbit_error") is not None)
        periods = [f["period"] for f in fits if f.get("period") is not None]
        out[label] = {
            "optimizer": runs[0]["optimizer"], "plan": runs[0]["plan"], "settings": runs[0]["settings"],
            "seeds": [r["seed"] for r in runs], "budget": runs[0]["budget"],
            "evaluations_median": _quartiles(r["evaluations"] for r in runs)[0],
            "final_error_median": med, "final_error_iqr": iqr,
            "final_error_per_seed": [r["final_error"] for r in runs],
            "stage_error_median": stage_med, "stage_error_iqr": stage_iqr,
            "evaluations_to_paper_error": reach, "evaluations_to_paper_error_per_seed": reach_seeds,
            "seconds": sec_med, "seconds_iqr": sec_iqr,
            "orbit_error_median": orbit_med, "orbit_error_iqr": orbit_iqr,
            "window_error_per_seed": [f.get("window_error") for f in fits],
            "orbit_error_per_seed": [f.get("orbit_error") for f in fits],
            "period_range": [min(periods), max(periods)] if periods else None,
            "settled": sum(bool(f.get("settled")) for f in fits),
        }
    return out


def summary_table(summary: dict[str, Any], thresholds: Sequence[float] = paper.STAGE_ERRORS) -> str:
    """Markdown: per optimizer the final error (median [IQR]), each stage's error median, the
    evaluations to the paper's error per stage (median; "-" when fewer than half reached it,
    with how many seeds did), evaluations used and seconds per run."""
    def pct(v):
        return "-" if v is None else f"{100 * v:.1f}"

    head = ["optimizer", "final error % (median [IQR])"] + [f"stage {k + 1} %" for k in range(N_STAGES)] + \
        [f"evals to paper s{k + 1} ({100 * thresholds[k]:.1f} %)" for k in range(N_STAGES)] + \
        ["orbit error % (median)", "period s", "settled", "evaluations", "s / run"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, s in summary.items():
        iqr = s["final_error_iqr"]
        final = f"{pct(s['final_error_median'])} [{pct(iqr[0])}, {pct(iqr[1])}]" if iqr else "-"
        reach = []
        for k in range(N_STAGES):
            n_ok = sum(x is not None for x in s["evaluations_to_paper_error_per_seed"][k])
            n = len(s["evaluations_to_paper_error_per_seed"][k])
            m = s["evaluations_to_paper_error"][k]
            reach.append(f"{'-' if m is None else m} ({n_ok}/{n})")
        span = s.get("period_range")
        orbit = [pct(s.get("orbit_error_median")), "-" if not span else f"{span[0]:.3f}-{span[1]:.3f}",
                 f"{s.get('settled', 0)}/{len(s['seeds'])}"]
        row = [label, final] + [pct(v) for v in s["stage_error_median"]] + reach + orbit + \
            [f"{s['evaluations_median']:.0f}" if s["evaluations_median"] is not None else "-",
             f"{s['seconds']:.1f}" if s["seconds"] is not None else "-"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
