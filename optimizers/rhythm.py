"""Does the fit hold? Runs of the staged protocol by objective, and what their CPGs do when left running.

:func:`rhythm_experiment` runs each (gait, optimizer, seed) with the chosen objective
(``RunConfig.objective``), then measures the fitted CPG from t = 0 to :data:`LATE_WINDOW`'s end:
its period (left hip pitch, :func:`nao_cpg_env.fit.measure_period`) against the reference's, and
the error over the late window at the run's kept phase against the run's own fit error (the
"fit holds" ratio). :func:`protocol_speed` times the window and the cycle protocol in one process,
with the time spent inside the CPG kernel. docs/fit.md quotes both.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from nao_cpg_env import fit
from nao_cpg_env.metrics import relative_error

from nao_cpg_env.jsonio import write_json
from .checkpoint import CHECKPOINT_NAME
from .protocol import RunConfig, network_for, run_protocol
from nao_cpg_env.paper import GAITS

#: The late window the issue's "fit holds" target reads, seconds of CPG time.
LATE_WINDOW: tuple[float, float] = (100.0, 120.0)
#: Targets: period within this fraction of the reference's; late error within this factor of the fit error.
PERIOD_TOLERANCE: float = 0.005
HOLD_FACTOR: float = 1.2
#: The oscillation (RMS about the mean) of every joint over the late window within this fraction of
#: its oscillation over the fit's orbit window: the relative error is dominated by the joints' mean
#: postures, so an orbit that dies away can pass the error ratio; this one it cannot.
AMPLITUDE_TOLERANCE: float = 0.2
OPTIMIZERS: tuple[str, ...] = ("ga", "cmaes")


def settings_for(optimizer: str, generations: int | None = None, overrides: dict[str, Any] | None = None):
    """The registered optimizer's settings with ``overrides``, at the evaluations per stage of the
    paper's GA (``generations`` per stage, default the paper's): every optimizer gets the same budget."""
    from . import registry
    from .ga import GASettings

    ga = GASettings() if generations is None else GASettings(generations=int(generations))
    return registry.settings_from(optimizer, ga.evaluations, overrides)


def left_running(result: dict[str, Any], late: tuple[float, float] = LATE_WINDOW) -> dict[str, Any]:
    """The run's genome from t = 0 to ``late[1]``: period over ``late`` and the late error at the kept phase."""
    net = network_for(result["gait"])
    ref = fit.load_periodic_reference(result["reference"]["source"], period=result["settings"]["period"])
    dt = float(result["settings"]["dt"])
    genome = np.asarray(result["genome"], dtype=float)
    window = fit.FitWindow.build(net, ref, late, dt)
    y, diverged = net.simulate(genome[None], late[1], dt=dt, return_status=True, check_bounds=False,
                               substeps=result["settings"].get("substeps", "auto"))
    if diverged[0]:
        return {"late_window": list(late), "diverged": True}
    yl = y[0][window.rows]
    orbit = fit.window_for("cycle", net, ref, dt)
    yo = y[0][orbit.rows]
    amplitude_ratio = np.std(yl, axis=0) / np.maximum(np.std(yo, axis=0), 1e-12)
    shift = float(result["reference"]["shift"])
    per_joint = relative_error(yl, window.target(shift))
    rhythm = fit.CPG_JOINTS.index(fit.RHYTHM_JOINT)
    period, _ = fit.measure_period(yl[None, :, rhythm], dt, fit.rhythm_level(ref), float(window.times[0]))
    fit_error = float(result["relative_error_mean"])
    late_error = float(np.mean(per_joint))
    from nao_cpg_env.cpg import accuracy

    check = accuracy.integration_errors(net, genome[None], substeps=(result["settings"].get("substeps", "auto"),))
    p = float(period[0])
    return {
        "late_window": list(late), "diverged": False, "period": p if np.isfinite(p) else None,
        "period_error": (p / ref.period - 1.0) if np.isfinite(p) else None,
        "period_within_tolerance": bool(np.isfinite(p) and abs(p / ref.period - 1.0) <= PERIOD_TOLERANCE),
        "late_error_kept_phase": late_error, "late_error_per_joint": dict(zip(fit.CPG_JOINTS, map(float, per_joint))),
        "fit_error": fit_error, "hold_ratio": late_error / fit_error if fit_error > 0 else None,
        "fit_holds": bool(late_error <= HOLD_FACTOR * fit_error),
        "amplitude_ratio_per_joint": dict(zip(fit.CPG_JOINTS, map(float, amplitude_ratio))),
        "amplitude_holds": bool(np.all(np.abs(amplitude_ratio - 1.0) <= AMPLITUDE_TOLERANCE)),
        # the run's integration against the converged one (nao_cpg_env.cpg.accuracy, 10-60 s)
        "integration_error": float(next(iter(check["errors"].values()))[0]),
    }


def run_label(objective: str, period_fit: str = "term", neuron_peak: float | None = None,
              circular_inhibition: str = "straight") -> str:
    """The folder and summary name of :func:`rhythm_experiment`'s runs: the objective, with
    ``_<period_fit>`` where it is not the default ("cycle_retime"), ``_peak<Y>`` with a neuron peak
    and ``_inhibition<how>`` where the circular inhibition is not the paper's."""
    label = objective if period_fit == "term" else f"{objective}_{period_fit}"
    label = label if neuron_peak is None else f"{label}_peak{neuron_peak:g}"
    return label if circular_inhibition == "straight" else f"{label}_inhibition{circular_inhibition}"


def rhythm_experiment(out_dir: str | Path, gaits=GAITS, optimizers=OPTIMIZERS, seeds=range(5),
                      objective: str = "cycle", generations: int | None = None, progress: bool = False,
                      overrides: dict[str, dict[str, Any]] | None = None, retime: bool = False,
                      period_fit: str = "term", neuron_peak: float | None = None,
                      circular_inhibition: str = "straight") -> dict[str, Any]:
    """Run every (gait, optimizer, seed) into ``out_dir/<label>/<gait>_<optimizer>_s<seed>`` (resuming a
    run whose checkpoint is there), then :func:`left_running`; writes ``out_dir/rhythm_<label>.json``
    after every run and returns it (``label``: the objective, ``cycle_retime`` for ``period_fit="retime"``).
    ``overrides``: per optimizer name, settings to change (``--set OPT.KEY=VALUE``).
    ``retime``: also the run's genome time-scaled to the reference period (:func:`retimed`), left running.
    ``neuron_peak``: the hip pitches' neurons output-scaled after stage 1 (``RunConfig.neuron_peak``).
    ``circular_inhibition``: the circular runs' (``RunConfig.circular_inhibition``)."""
    out_dir = Path(out_dir)
    label = run_label(objective, period_fit, neuron_peak, circular_inhibition)
    summary: dict[str, Any] = {"objective": objective, "period_fit": period_fit, "neuron_peak": neuron_peak,
                               "circular_inhibition": circular_inhibition,
                               "generations": generations,
                               "late_window": list(LATE_WINDOW), "period_tolerance": PERIOD_TOLERANCE,
                               "hold_factor": HOLD_FACTOR, "amplitude_tolerance": AMPLITUDE_TOLERANCE, "retime": retime,
                               "overrides": overrides or {}, "runs": []}
    path = out_dir / f"rhythm_{label}.json"
    for gait in gaits:
        for optimizer in optimizers:
            for seed in seeds:
                settings = settings_for(optimizer, generations, (overrides or {}).get(optimizer))
                inhibition = circular_inhibition if gait == "circular" else "straight"
                cfg = RunConfig(gait=gait, seed=int(seed), objective=objective, settings=settings, period_fit=period_fit,
                                neuron_peak=neuron_peak, circular_inhibition=inhibition)
                run_dir = out_dir / label / f"{gait}_{optimizer}_s{seed}"
                resume = (run_dir / CHECKPOINT_NAME).is_file()
                t0 = time.perf_counter()
                result = run_protocol(cfg, run_dir, resume=resume, progress=progress, figures=False,
                                      command=f"nao-cpg rhythm --gaits {gait} --optimizers {optimizer} --seeds {seed} "
                                              f"--objective {objective} --period-fit {period_fit}"
                                              + ("" if neuron_peak is None else f" --neuron-peak {neuron_peak:g}")
                                              + ("" if inhibition == "straight" else f" --circular-inhibition {inhibition}"))
                row = {"gait": gait, "optimizer": optimizer, "seed": int(seed), "seconds": time.perf_counter() - t0,
                       "stages": [{"stage": s["stage"], "error": s["relative_error"],
                                   "period_term": s.get("period_term", 0.0), "period": s.get("period"),
                                   "retime_factor": s.get("retime_factor")}
                                  for s in result["stages"]],
                       "fit": result["fit"], "integration": result["integration"],
                       "left_running": left_running(result)}
                if retime:
                    row["retimed"] = retimed(result)
                summary["runs"].append(row)
                write_json(path, summary)
    summary["targets"] = targets(summary["runs"])
    write_json(path, summary)
    return summary


def retimed(result: dict[str, Any]) -> dict[str, Any]:
    """The run's genome with its time constants scaled so that its settled period is the reference's
    (:func:`nao_cpg_env.fit.retime`: the Matsuoka equations' time-scale symmetry, the orbit's shape kept),
    its figures and :func:`left_running` (kept phase and fit error: the retimed genome's own, of the run's
    objective); ``{"error": ...}`` where it cannot be retimed (no rhythm, a time constant at its bound)."""
    net = network_for(result["gait"])
    ref = fit.load_periodic_reference(result["reference"]["source"], period=result["settings"]["period"])
    try:
        genome, record = fit.retime(net, np.asarray(result["genome"], dtype=float), ref, float(result["settings"]["dt"]),
                                    result["settings"].get("substeps", "auto"))
    except ValueError as err:
        return {"error": str(err)}
    after = record["after"]
    window = result.get("objective", "window") == "window"
    shifted = dict(result, genome=genome.tolist(),
                   relative_error_mean=after["window_error"] if window else after["orbit_shape_error"],
                   reference=dict(result["reference"], shift=after["window_shift"] if window else after["orbit_shift"]))
    return {"retime": record, "genome": genome.tolist(), "left_running": left_running(shifted)}


def targets(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per (gait, optimizer): seeds whose period is within tolerance and whose fit holds, and the mean per-stage errors."""
    table: dict[str, Any] = {}
    for row in runs:
        key = f"{row['gait']}/{row['optimizer']}"
        t = table.setdefault(key, {"seeds": 0, "period_ok": 0, "fit_holds": 0, "amplitude_holds": 0, "stage_errors": []})
        t["seeds"] += 1
        lr = row["left_running"]
        t["period_ok"] += int(bool(lr.get("period_within_tolerance")))
        t["fit_holds"] += int(bool(lr.get("fit_holds")))
        t["amplitude_holds"] += int(bool(lr.get("amplitude_holds")))
        t["stage_errors"].append([s["error"] for s in row["stages"]])
        if "retimed" in row:
            rl = row["retimed"].get("left_running") or {}
            for key in ("period_ok", "fit_holds", "amplitude_holds"):
                t[f"retimed_{key}"] = t.get(f"retimed_{key}", 0) + int(bool(rl.get(
                    {"period_ok": "period_within_tolerance"}.get(key, key))))
    for t in table.values():
        t["stage_error_mean"] = np.mean(t.pop("stage_errors"), axis=0).tolist()
    return table


def protocol_speed(out_dir: str | Path, generations: int, gait: str = "straight", seed: int = 0) -> dict[str, Any]:
    """Wall time of the staged GA protocol with the window and with the cycle objective (default
    integration), and of the window protocol at one substep (the former integration), in one
    process, each with the seconds its CPG kernel calls took."""
    from nao_cpg_env.cpg import kernel

    from .ga import GASettings

    real = kernel.integrate
    spent = [0.0]

    def timed(*args, **kwargs):
        t = time.perf_counter()
        try:
            return real(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t

    rows = {}
    kernel.integrate = timed
    try:
        for label, objective, substeps, period_fit in (
                ("window_1_substep", "window", 1, "term"), ("window", "window", "auto", "term"),
                ("cycle", "cycle", "auto", "term"), ("cycle_retime", "cycle", "auto", "retime")):
            cfg = RunConfig(gait=gait, seed=seed, objective=objective, substeps=substeps,
                            settings=GASettings(generations=int(generations)), period_fit=period_fit)
            spent[0] = 0.0
            t0 = time.perf_counter()
            result = run_protocol(cfg, Path(out_dir) / f"speed_{label}", progress=False, figures=False)
            wall = time.perf_counter() - t0
            rows[label] = {"wall_s": wall, "kernel_s": spent[0], "wall_over_kernel": wall / max(spent[0], 1e-9),
                           "protocol_s": result["seconds"], "relative_error_mean": result["relative_error_mean"]}
    finally:
        kernel.integrate = real
    rows["cycle_over_window"] = rows["cycle"]["wall_s"] / rows["window"]["wall_s"]
    rows["cycle_over_window_1_substep"] = rows["cycle"]["wall_s"] / rows["window_1_substep"]["wall_s"]
    rows["cycle_retime_over_window"] = rows["cycle_retime"]["wall_s"] / rows["window"]["wall_s"]
    rows["generations"] = int(generations)
    write_json(Path(out_dir) / "protocol_speed.json", rows)
    return rows
