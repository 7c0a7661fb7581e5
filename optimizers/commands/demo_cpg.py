"""Simulate the paper's CPG genome and plot / summarise the eight oscillator outputs.

Writes ``DIR/cpg_demo.png`` (one panel per joint, radians vs time) and ``DIR/cpg_demo.json``
(per joint over the analysis window: mean, amplitude = half the peak-to-peak range,
period from the autocorrelation; and the left-right hip-pitch phase lag). The paper
genome (Table 1/2 + the reconstructed appendix) is not expected to reproduce the
paper's Fig. 5: see ``nao_cpg_env.cpg.paper_values``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from optimizers.commands import _args
from optimizers.commands._types import finite_float, positive_float
from nao_cpg_env.paper import GAITS

NAME = "demo-cpg"
ORDER = 95
HELP = "simulate the paper's CPG genome and plot / summarise the eight oscillator outputs"


def autocorrelation_period(y: np.ndarray, dt: float) -> float | None:
    """Lag of the highest autocorrelation peak after its first zero crossing (parabolic refinement).

    ``None`` when the signal is flat or has no such peak (not periodic within the window).
    """
    y = np.asarray(y, float) - np.mean(y)
    if np.ptp(y) < 1e-9:
        return None
    n = y.size
    ac = np.correlate(y, y, mode="full")[n - 1:] / (np.arange(n, 0, -1) * np.var(y))
    ac = ac[: n // 2]
    below = np.flatnonzero(ac < 0)
    if below.size == 0:
        return None
    start = below[0]
    peaks = [k for k in range(start + 1, ac.size - 1) if ac[k] >= ac[k - 1] and ac[k] > ac[k + 1] and ac[k] > 0.2]
    if not peaks:
        return None
    k = peaks[0]
    a, b, c = ac[k - 1], ac[k], ac[k + 1]
    shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
    return float((k + shift) * dt)


def phase_lag(a: np.ndarray, b: np.ndarray, dt: float, period: float | None) -> float | None:
    """Lag of ``b`` behind ``a`` as a fraction of ``period`` (0 = in phase, 0.5 = anti-phase)."""
    if period is None or np.ptp(a) < 1e-9 or np.ptp(b) < 1e-9:
        return None
    a, b = a - a.mean(), b - b.mean()
    n = int(round(period / dt))
    scores = [np.dot(a[: a.size - k], b[k:]) for k in range(min(n, a.size - 1))]
    return float(np.argmax(scores) * dt / period)


def configure(ap: argparse.ArgumentParser) -> None:
    from nao_cpg_env.paper import FIT_WINDOW

    ap.add_argument("--gait", choices=GAITS, default="straight")
    ap.add_argument("--duration", type=positive_float, default=20.0)
    from nao_cpg_env.cpg import DEFAULT_DT

    ap.add_argument("--dt", type=positive_float, default=DEFAULT_DT)
    ap.add_argument("--window-start", type=finite_float(0.0), default=FIT_WINDOW[0],
                    help="analysis window start, s (default: start of the paper's fit window)")
    ap.add_argument("--out", type=Path, default=Path("results"))


def main(argv: list[str] | None = None) -> dict:
    """``nao-cpg demo-cpg`` called from Python; returns the summary."""
    return execute(_args.parse(configure, argv, "nao-cpg demo-cpg"))


def run(args: argparse.Namespace) -> int:
    execute(args)
    return 0


def execute(args: argparse.Namespace) -> dict:
    from nao_cpg_env.paper import FIT_WINDOW, GAIT_PERIOD

    if not 0 <= args.window_start < args.duration:
        raise ValueError(f"--window-start {args.window_start} must lie in [0, duration={args.duration})")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nao_cpg_env.networks import paper_genome, paper_network

    net = paper_network(args.gait)
    t = net.times(args.duration, args.dt)
    y = net.simulate(paper_genome(args.gait), args.duration, args.dt)[0]
    window = t > args.window_start
    joints = {}
    for j, name in enumerate(net.joint_names):
        w = y[window, j]
        joints[name] = {
            "mean_rad": float(w.mean()), "amplitude_rad": float(np.ptp(w) / 2),
            "min_rad": float(w.min()), "max_rad": float(w.max()),
            "period_s": autocorrelation_period(w, args.dt),
        }
    hip_period = joints["LHipPitch"]["period_s"]
    result = {
        "gait": args.gait, "duration_s": args.duration, "dt": args.dt,
        "window_s": [args.window_start, args.duration], "paper_gait_period_s": GAIT_PERIOD,
        "hip_pitch_phase_lag_cycles": phase_lag(y[window, 0], y[window, 1], args.dt, hip_period),
        "joints": joints,
    }

    args.out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    for j, (ax, name) in enumerate(zip(axes.T.ravel(), net.joint_names)):
        ax.plot(t, y[:, j], lw=1)
        ax.axvspan(*FIT_WINDOW, color="0.9", zorder=0)
        per = joints[name]["period_s"]
        ax.set_title(f"{name}  (period {per:.2f} s)" if per else f"{name}  (no period)", fontsize=9)
        ax.set_ylabel("rad")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"CPG outputs, paper genome ({args.gait}); grey: fit window {FIT_WINDOW} s")
    fig.tight_layout()
    fig.savefig(args.out / "cpg_demo.png", dpi=110)
    plt.close(fig)
    (args.out / "cpg_demo.json").write_text(json.dumps(result, indent=2))

    print(f"{args.gait}: paper genome, {args.duration:g} s at dt={args.dt}; window t > {args.window_start:g} s")
    print(f"{'joint':12s} {'mean':>8s} {'amp':>7s} {'period':>7s}")
    for name, s in joints.items():
        per = f"{s['period_s']:.2f}" if s["period_s"] else "-"
        print(f"{name:12s} {s['mean_rad']:8.3f} {s['amplitude_rad']:7.3f} {per:>7s}")
    print(f"hip-pitch phase lag (cycles): {result['hip_pitch_phase_lag_cycles']}")
    print(f"wrote {args.out / 'cpg_demo.png'} and {args.out / 'cpg_demo.json'}")
    return result

