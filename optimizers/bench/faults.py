"""Measure the hardening figures quoted in docs/hardening.md: how long ``nao-cpg compare``
(process backend) takes to end after a Ctrl-C, and a run's peak memory on a long, slow
reference beside the shipped one. Prints them and writes ``results/bench_faults.json``.

    python scripts/bench/bench_faults.py [--repeats 3] [--minutes 30]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

_MEMORY_RUN = textwrap.dedent("""
    import json, resource, sys, time
    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig, run_protocol
    cfg = RunConfig(gait="straight", reference=sys.argv[1], seed=0, plan="joint", phase="free",
                    settings=GASettings(population=4, generations=1))
    t0 = time.perf_counter()
    run_protocol(cfg, sys.argv[2], progress=False, figures=False)
    print(json.dumps({"peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                      "seconds": time.perf_counter() - t0}))
""")


def _env() -> dict:
    root = Path(__file__).resolve().parents[2]
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}


def slow_reference(path: Path, period: float, minutes: float) -> Path:
    """The shipped straight gait slowed to ``period`` s, ``minutes`` long at 100 Hz, as a CSV."""
    from nao_cpg_env.reference import load_reference

    ref = load_reference("straight")
    t = np.arange(0.0, 60.0 * minutes, 0.01)
    phase = np.mod(t * ref.period / period, ref.period)
    cols = [np.interp(phase, ref.time, ref.angles[:, j], period=ref.period) for j in range(len(ref.joint_names))]
    with open(path, "w") as fh:
        fh.write("time," + ",".join(ref.joint_names) + "\n")
        np.savetxt(fh, np.column_stack([t] + cols), fmt="%.4f", delimiter=",")
    return path


def interrupt_compare(folder: Path, presses: int = 1, workers: int = 2) -> dict:
    """Start ``nao-cpg compare`` (process backend, ``workers`` parallel runs), wait until every
    running run has checkpointed, send the terminal's Ctrl-C (SIGINT to the process group)
    ``presses`` times and time the exit."""
    cmd = [sys.executable, "-m", "optimizers", "compare", "--evaluations", "500000", "--seeds", "0", "1",
           "--optimizers", "ga", "cmaes", "--workers", str(workers), "--backend", "process", "--out", str(folder)]
    proc = subprocess.Popen(cmd, env=_env(), start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        t_start = time.monotonic()
        while len(list(folder.glob("runs/*/seed_*/checkpoint.*"))) < workers:
            if proc.poll() is not None or time.monotonic() - t_start > 300:
                raise RuntimeError(f"compare did not get going: {proc.communicate()[0][-2000:]}")
            time.sleep(0.1)
        t0 = time.monotonic()
        for _ in range(presses):
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.05)
        output, _ = proc.communicate(timeout=120)
        seconds = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    resume = next((line for line in output.splitlines() if "--resume" in line), "")
    return {"presses": presses, "seconds_to_exit": seconds, "exit_code": proc.returncode,
            "summary_written": (folder / "summary.json").is_file(), "resume_line": resume.strip()}


def memory(folder: Path, minutes: float, period: float) -> dict:
    """Peak RSS of a tiny run on the shipped reference and on a long, slow one."""
    slow = slow_reference(folder / "slow.csv", period, minutes)
    out = {"minutes": minutes, "period": period, "csv_mb": slow.stat().st_size / 2**20}
    for name, ref in (("shipped", "straight"), ("slow", str(slow))):
        proc = subprocess.run([sys.executable, "-c", _MEMORY_RUN, ref, str(folder / name)], env=_env(),
                              capture_output=True, text=True, timeout=3600)
        if proc.returncode:
            raise RuntimeError(proc.stderr[-2000:])
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        out[f"{name}_peak_mb"], out[f"{name}_seconds"] = r["peak_kb"] / 1024, r["seconds"]
    out["extra_mb"] = out["slow_peak_mb"] - out["shipped_peak_mb"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="Ctrl-C trials per number of presses")
    ap.add_argument("--minutes", type=float, default=30.0, help="length of the slow reference")
    ap.add_argument("--period", type=float, default=20.0, help="period of the slow reference (s)")
    ap.add_argument("--out", type=Path, default=Path("results") / "bench_faults.json")
    args = ap.parse_args(argv)
    report: dict = {"interrupts": [], "machine_cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        for presses in (1, 2):
            for k in range(args.repeats):
                r = interrupt_compare(Path(tmp) / f"c{presses}_{k}", presses)
                report["interrupts"].append(r)
                print(f"Ctrl-C x{presses}: exit {r['exit_code']} after {r['seconds_to_exit']:.2f} s, "
                      f"summary {'written' if r['summary_written'] else 'not written'}", flush=True)
        report["memory"] = memory(Path(tmp), args.minutes, args.period)
    m = report["memory"]
    print(f"{m['minutes']:g}-minute reference at {m['period']:g} s ({m['csv_mb']:.1f} MB CSV): peak "
          f"{m['slow_peak_mb']:.0f} MB vs {m['shipped_peak_mb']:.0f} MB on the shipped one "
          f"(+{m['extra_mb']:.0f} MB), {m['slow_seconds']:.1f} s vs {m['shipped_seconds']:.1f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0
