"""Time the NAO deployment's control loop against its control period, and the sim-first check.

Measured per gait (the shipped genome, defaults of ``nao-cpg deploy``):

- ``reset_s``: the controller's start (the CPG's 10 s warm-up in the online form);
- per control tick, the computer's share of the loop: ``OpenLoopCPG`` + ``StartBlend`` step
  and the ``CommandFilter`` (median, 99th percentile, max, in ms, and the median as a
  fraction of the control period); the network round trips to NAOqi come on top;
- ``sim_first_s``: the whole sim-first check (stream + MuJoCo), wall time;
- with ``--qi`` (needs the ``qi`` package): a whole deployment over a real LibQi connection
  to the fake NAOqi served in a subprocess on this machine (:mod:`nao_cpg_env.naoqi.serve`),
  the missed-deadline stop switched off: how late each tick's command went out after its
  period ended (median, 99th percentile, max, ms) and the fraction of ticks that would have
  stopped the run at the default bound (2 periods).

Prints a table and writes ``results/bench_deploy.json``. Timings on a loaded machine are
noisy: the control period is the baseline, quote ratios.

    python scripts/bench/bench_deploy.py [--robot v5|v6] [--qi]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from nao_cpg_env.paper import GAITS


def measure(gait: str, control_period: float) -> dict:
    from nao_cpg_env import robot
    from nao_cpg_env.genomes import default_genome
    from nao_cpg_env.naoqi.deploy import DeployConfig, command_stream, sim_first

    config = DeployConfig(gait=gait, control_period=control_period)
    genome = default_genome(gait)
    pose = robot.stand_pose_vector()
    t = time.perf_counter()
    controller = config.controller(genome, pose)
    reset_s = time.perf_counter() - t
    filt = config.command_filter()
    filt.reset(pose)
    ticks = np.empty(config.n_ticks)
    for n in range(config.n_ticks):
        t = time.perf_counter()
        filt(controller.step(None)[0])
        ticks[n] = time.perf_counter() - t
    t = time.perf_counter()
    verdict = sim_first(command_stream(genome, config), config)
    sim_s = time.perf_counter() - t
    ms = 1000 * ticks
    return {"gait": gait, "control_period_ms": 1000 * control_period, "ticks": int(config.n_ticks),
            "reset_s": reset_s, "tick_median_ms": float(np.median(ms)), "tick_p99_ms": float(np.percentile(ms, 99)),
            "tick_max_ms": float(ms.max()), "tick_median_over_period": float(np.median(ticks) / control_period),
            "sim_first_s": sim_s, "sim_first_accepted": bool(verdict.accepted)}


def measure_qi_loopback(control_period: float, n_cycles: int = 2, port: int = 19559) -> dict:
    """A deployment over ``qi`` to the fake NAOqi served in a subprocess (see the module docstring)."""
    import csv
    import os
    import subprocess
    import sys
    import tempfile

    from nao_cpg_env.genomes import default_genome
    from nao_cpg_env.naoqi.deploy import DeployConfig, deploy
    from nao_cpg_env.naoqi.safety import MAX_LATE_PERIODS
    from nao_cpg_env.naoqi.session import connect

    config = DeployConfig(control_period=control_period, n_cycles=n_cycles, max_late_periods=1e9)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(Path(__file__).resolve().parents[2]),
                                                                     os.environ.get("PYTHONPATH")])))
    server = subprocess.Popen([sys.executable, "-m", "nao_cpg_env.naoqi.serve", "--port", str(port)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        server.stdout.readline()  # "fake NAOqi at ..."
        session = connect("127.0.0.1", port)
        memory = session.service("ALMemory")
        from nao_cpg_env.naoqi.keys import SENSOR_KEYS

        round_trip = []
        for _ in range(200):
            t = time.perf_counter()
            memory.getListData(list(SENSOR_KEYS))
            round_trip.append(time.perf_counter() - t)
        with tempfile.TemporaryDirectory() as tmp:
            report = deploy(session, default_genome("straight"), config, log_path=Path(tmp) / "log.csv")
            with open(Path(tmp) / "log.csv") as fh:
                sent = np.array([float(r[0]) for r in list(csv.reader(fh))[1:]])
    finally:
        server.terminate()
        server.wait()
    late = 1000 * (sent - control_period * (np.arange(sent.size) + 1))
    rt = 1000 * np.array(round_trip)
    return {"qi_read_sensors_median_ms": float(np.median(rt)), "qi_read_sensors_p99_ms": float(np.percentile(rt, 99)),
            "qi_ticks": int(sent.size), "qi_stop": report.stop_reason, "qi_late_median_ms": float(np.median(late)),
            "qi_late_p99_ms": float(np.percentile(late, 99)), "qi_late_max_ms": float(late.max()),
            "qi_fraction_beyond_bound": float(np.mean(late > 1000 * MAX_LATE_PERIODS * control_period))}


def main(argv: list[str] | None = None) -> None:
    from nao_cpg_env.controllers import CONTROL_PERIOD_V5, CONTROL_PERIOD_V6

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", choices=("v5", "v6"), default="v5")
    ap.add_argument("--qi", action="store_true", help="also deploy over qi to the fake NAOqi in a subprocess")
    ap.add_argument("--out", default="results/bench_deploy.json")
    args = ap.parse_args(argv)
    period = CONTROL_PERIOD_V6 if args.robot == "v6" else CONTROL_PERIOD_V5
    rows = [measure(g, period) for g in GAITS]
    print(f"{'gait':9s} {'reset s':>8s} {'tick ms (median / p99 / max)':>30s} {'median/period':>14s} {'sim first s':>12s}")
    for r in rows:
        print(f"{r['gait']:9s} {r['reset_s']:8.2f} {r['tick_median_ms']:10.3f} / {r['tick_p99_ms']:6.3f} / "
              f"{r['tick_max_ms']:7.3f} {r['tick_median_over_period']:14.3f} {r['sim_first_s']:12.2f}")
    payload = {"robot": args.robot, "rows": rows}
    if args.qi:
        payload["qi_loopback"] = q = measure_qi_loopback(period)
        print(f"over qi to the fake NAOqi: one sensor read {q['qi_read_sensors_median_ms']:.2f} ms median, "
              f"{q['qi_read_sensors_p99_ms']:.2f} ms p99")
        print(f"over qi to the fake NAOqi ({q['qi_ticks']} ticks, {q['qi_stop']}): command sent after its period ended "
              f"by {q['qi_late_median_ms']:.1f} ms median, {q['qi_late_p99_ms']:.1f} ms p99, {q['qi_late_max_ms']:.1f} ms max; "
              f"{100 * q['qi_fraction_beyond_bound']:.1f} % of ticks beyond the 2-period bound")
    from nao_cpg_env.jsonio import write_json

    out = Path(args.out)
    write_json(out, payload)
    print(f"wrote {out}")
