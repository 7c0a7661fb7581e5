"""Writing a run's outputs: result.json, the paper-style tables, fit.png and convergence.png."""

from __future__ import annotations

import csv
import io
import platform
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from nao_cpg_env.jsonio import write_json  # noqa: F401  (one JSON writer)
from nao_cpg_env.metrics import relative_error, relative_error_shifted

#: Row order of the paper's Table 1 / Table 2.
TABLE_ROWS: tuple[str, ...] = ("tau1", "tau2", "beta", "r", "c1", "c2")
_PACKAGES = ("nao-cpg", "numpy", "scipy", "deap", "numba", "mujoco", "gymnasium", "matplotlib", "ray")


def package_versions(names: Iterable[str] = _PACKAGES) -> dict[str, str | None]:
    """Installed versions of the packages a result depends on (None if absent), plus Python's."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def save_figure(fig, path: Path, **kwargs) -> None:
    """``fig.savefig`` into ``path`` atomically (the format from the suffix)."""
    from nao_cpg_env.atomic import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **kwargs)


def parameter_table(net, genome: NDArray[np.float64]) -> tuple[list[str], list[list[Any]]]:
    """Internal + external genes in the layout of the paper's Table 1 / 2:
    (column headers = oscillator groups, rows = [parameter, value per group])."""
    groups: list[str] = []
    cells: dict[tuple[str, str], float] = {}
    for name, kind, value in zip(net.gene_names, net.gene_kinds, np.asarray(genome, dtype=float)):
        if kind == "inhibition":
            continue
        group, param = name.rsplit(".", 1)
        if group not in groups:
            groups.append(group)
        cells[(param, group)] = float(value)
    params = [p for p in TABLE_ROWS if any((p, g) in cells for g in groups)]
    params += sorted({p for p, _ in cells} - set(params))
    rows = [[p] + [cells.get((p, g)) for g in groups] for p in params]
    return groups, rows


def inhibition_matrix(net, genome: NDArray[np.float64]) -> tuple[tuple[str, ...], NDArray[np.float64]]:
    """(neuron names, W 16 x 16) with ``W[i, j]`` the inhibition of neuron i by neuron j, as the paper's appendix."""
    params = net.decode(np.asarray(genome, dtype=float)[None, :], check_bounds=False)
    return tuple(net.neuron_names), params.W[0]


def _markdown(headers: Sequence[str], rows: Sequence[Sequence[Any]], fmt: str = "{:.3f}") -> str:
    def cell(v):
        if v is None:
            return ""
        return fmt.format(v) if isinstance(v, (float, np.floating)) else str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def fit_lines(fit: dict[str, Any]) -> list[str]:
    """Markdown lines of a :func:`nao_cpg_env.fit.fit_record`: window error, orbit error, period, settled."""
    def pct(v):
        return "-" if v is None else f"{100 * v:.2f} %"

    period = "no rhythm" if fit.get("period") is None else f"{fit['period']:.4f} s"
    drift = "-" if fit.get("period_drift") is None else f"{fit['period_drift']:+.4f} s"
    return ["| window error (10-15 s) | orbit error | orbit shape error | period term | period drift (term) "
            "| period (reference) | settled |",
            "|---|---|---|---|---|---|---|",
            f"| {pct(fit.get('window_error'))} | {pct(fit.get('orbit_error'))} | {pct(fit.get('orbit_shape_error'))} | "
            f"{pct(fit.get('period_term'))} | {drift} ({pct(fit.get('period_drift_term'))}) | "
            f"{period} ({fit.get('reference_period', float('nan')):.4f} s) | {'yes' if fit.get('settled') else 'no'} |"]


def write_tables(out_dir: Path, net, genome: NDArray[np.float64], title: str, fit: dict[str, Any] | None = None) -> None:
    """``table.md`` (the fit by both objectives when ``fit`` is given, parameters as Table 1/2,
    then the inhibition matrix as the appendix) and ``table.csv`` (the parameters) plus ``inhibition.csv``."""
    out_dir = Path(out_dir)
    groups, rows = parameter_table(net, genome)
    neurons, W = inhibition_matrix(net, genome)
    head = ["Fit by both objectives (docs/fit.md; each at the genome's own best shift):", "", *fit_lines(fit), ""] if fit else []
    md = [f"# {title}", "", *head, "Internal parameters and inputs (layout of the paper's Table 1 / Table 2):", "",
          _markdown([""] + groups, rows), "",
          "Inhibition weights W[i <- j] (row: inhibited neuron i, column: source j; as the paper's appendix):", "",
          _markdown([""] + list(neurons), [[n] + [None if w == 0 else float(w) for w in W[i]] for i, n in enumerate(neurons)]), ""]
    from nao_cpg_env.atomic import atomic_write

    table = io.StringIO(newline="")
    writer = csv.writer(table)
    writer.writerow(["parameter"] + groups)
    writer.writerows([[r[0]] + ["" if v is None else f"{v:.6g}" for v in r[1:]] for r in rows])
    inhibition = io.StringIO(newline="")
    writer = csv.writer(inhibition)
    writer.writerow(["target \\ source"] + list(neurons))
    writer.writerows([[n] + [f"{w:.6g}" for w in W[i]] for i, n in enumerate(neurons)])
    # each file atomically: a failure leaves that file (and the ones after it) as they were
    atomic_write(out_dir / "table.md", "\n".join(md))
    atomic_write(out_dir / "table.csv", table.getvalue())
    atomic_write(out_dir / "inhibition.csv", inhibition.getvalue())


def full_fit(net, window, genome: NDArray[np.float64], shift: float) -> tuple[NDArray, NDArray, NDArray]:
    """(times, CPG outputs (T, 8), reference (T, 8)) over the fit window, whole network simulated."""
    y, diverged = net.simulate(np.asarray(genome, dtype=float)[None, :], window.duration, dt=window.dt,
                               return_status=True, check_bounds=False)
    return window.times, y[0][window.mask], window.target(shift)


#: How long :func:`limit_cycle` runs the fitted CPG on (s): 20 cycles of the paper's 3 s gait.
LIMIT_CYCLE_DURATION: float = 60.0


def limit_cycle(net, window, genome: NDArray[np.float64], shift: float,
                duration: float = LIMIT_CYCLE_DURATION) -> dict[str, Any]:
    """The fitted CPG run on past its fit window, which holds under two gait cycles and so
    barely constrains the period: the CPG's period (autocorrelation of the 8 outputs over the
    second half of ``duration``) beside the reference's, the phase it loses per cycle, and the
    relative error over a window as long as the fit window at the end of the run, with the
    same reference shift. ``period`` is None (with ``error``) when the outputs are not periodic;
    the late errors are None too when the CPG diverged. ``relative_error_late_best_shift_mean``
    scores that window at its own best shift: the settled waveform, with the drift taken out."""
    from .fitness import FitWindow, detect_period

    t, y, ok = _run_on(net, window, genome, duration)
    duration = float(t[-1])
    length = float(window.times[-1] - window.times[0])
    late = FitWindow.build(net, window.reference, (duration - length, duration), window.dt)
    out: dict[str, Any] = {"duration": duration, "reference_period": float(window.reference.period),
                           "late_window": [float(late.times[0]), float(late.times[-1])]}
    if not ok:
        return {**out, "period": None, "error": "the CPG diverged", "relative_error_late": None,
                "relative_error_late_mean": None, "relative_error_late_best_shift_mean": None}
    half = t >= duration / 2
    try:
        period = detect_period(t[half], y[half])
    except ValueError as exc:
        period, out["error"] = None, str(exc)
    out["period"] = period
    if period is not None:
        # cycles the CPG gains on the reference per reference period (> 0: the CPG runs fast)
        out["phase_drift_per_cycle"] = float(window.reference.period / period - 1.0)
    per_joint = relative_error(y[late.mask], late.target(shift))
    out["relative_error_late"] = {n: float(e) for n, e in zip(net.joint_names, per_joint)}
    out["relative_error_late_mean"] = float(np.mean(per_joint))
    # the same window at the best shift of its own: the waveform the CPG settled on, drift aside
    out["relative_error_late_best_shift_mean"] = best_shift_error(y[late.mask], late)
    return out


#: Most bytes of shifted reference windows :func:`best_shift_error` holds at once.
SHIFT_CHUNK_BYTES: int = 16 * 2**20


def best_shift_error(y: NDArray[np.float64], window, chunk_bytes: int = SHIFT_CHUNK_BYTES) -> float:
    """The lowest mean relative error of ``y`` (the window's samples, (T, J)) against the
    window's reference over every candidate shift (one per time step of a period), the shifted
    references built a chunk at a time so memory stays at ``chunk_bytes`` whatever the period."""
    shifts = window.shift_candidates()
    per_shift = max(1, y.size * 8)
    step = max(1, int(chunk_bytes // per_shift))
    best = np.inf
    for start in range(0, shifts.size, step):
        targets = np.stack([window.target(d) for d in shifts[start : start + step]])
        best = min(best, float(np.min(np.mean(relative_error_shifted(y, targets), axis=-1))))
    return best


def _run_on(net, window, genome: NDArray[np.float64], duration: float) -> tuple[NDArray, NDArray, bool]:
    """(times, outputs (T, 8), whether it stayed finite): the CPG from t = 0 to ``duration`` (at
    least twice the fit window's end), on the fit window's time step."""
    duration = max(float(duration), 2.0 * window.duration)
    y, diverged = net.simulate(np.asarray(genome, dtype=float)[None, :], duration, dt=window.dt,
                               return_status=True, check_bounds=False)
    y = np.asarray(y[0], dtype=float)
    return np.asarray(net.times(duration, window.dt), dtype=float), y, not bool(np.any(diverged)) and bool(np.all(np.isfinite(y)))


#: Panel layout of the joint figures: rows hip pitch, knee, ankle pitch, hip roll; columns left, right.
_PANELS = [["LHipPitch", "RHipPitch"], ["LKneePitch", "RKneePitch"], ["LAnklePitch", "RAnklePitch"], ["LHipRoll", "RHipRoll"]]


def _plot_joints(path: Path, names: Sequence[str], t, y, ref, titles: dict[str, str], title: str,
                 span: tuple[float, float] | None = None, figsize=(10, 9)) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(names)
    fig, axes = plt.subplots(4, 2, figsize=figsize, sharex=True)
    for r, pair in enumerate(_PANELS):
        for c, joint in enumerate(pair):
            ax, j = axes[r, c], names.index(joint)
            if span is not None:
                ax.axvspan(*span, color="0.85", lw=0)
            ax.plot(t, ref[:, j], "k--", lw=1.0, label="reference")
            ax.plot(t, y[:, j], "C0-", lw=1.0, label="CPG")
            ax.set_title(f"{joint}  ({titles[joint]})", fontsize=9)
            ax.set_ylabel("rad")
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time of CPG simulation (s)")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_fit(path: Path, net, window, genome: NDArray[np.float64], shift: float, title: str) -> dict[str, float]:
    """Fig. 5 / 6 style: 8 panels (rows hip pitch, knee, ankle pitch, hip roll; columns left, right),
    reference dashed, CPG solid. Returns the relative error per joint of the plotted fit."""
    t, y, ref = full_fit(net, window, genome, shift)
    err = relative_error(y, ref)
    _plot_joints(path, net.joint_names, t, y, ref,
                 {n: f"relative error {100 * e:.1f} %" for n, e in zip(net.joint_names, err)}, title)
    return {n: float(e) for n, e in zip(net.joint_names, err)}


def plot_limit_cycle(path: Path, net, window, genome: NDArray[np.float64], shift: float, title: str,
                     duration: float = LIMIT_CYCLE_DURATION) -> None:
    """The fitted CPG from t = 0 to ``duration`` beside the reference, the fit window shaded:
    whether the fit is the CPG's limit cycle or a passing transient."""
    t, y, ok = _run_on(net, window, genome, duration)  # y all NaN (nothing drawn) where the CPG diverged
    ref = window.reference.at(t - shift)
    length = float(window.times[-1] - window.times[0])
    if not ok:
        titles = {n: "the CPG diverged" for n in net.joint_names}
    else:
        late = t >= duration - length - 1e-9
        err = relative_error(y[late], ref[late])
        titles = {n: f"error over the last {length:.0f} s {100 * e:.0f} %" for n, e in zip(net.joint_names, err)}
    _plot_joints(path, net.joint_names, t, y, ref, titles, title,
                 span=(float(window.times[0]), float(window.times[-1])), figsize=(13, 9))


def plot_stage_histories(path: Path, histories: Sequence[tuple[str, Sequence[float]]], title: str) -> None:
    """Best objective per generation, one line per stage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, hist in histories:
        h = np.asarray(hist, dtype=float)
        ax.plot(np.arange(h.size), 100 * h, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("generation")
    ax.set_ylabel("best relative error (%)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def result_window(net, result: dict[str, Any]):
    """The fit window (with its reference, period and dt) a finished run's ``result.json`` was made on."""
    from .fitness import FitWindow, load_periodic_reference

    ref = load_periodic_reference(result["reference"]["source"], period=result["settings"]["period"],
                                  allow_out_of_range=bool(result["settings"].get("allow_out_of_range", False)))
    return FitWindow.build(net, ref, tuple(result["settings"]["window"]), result["settings"]["dt"])
