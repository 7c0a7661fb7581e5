"""Faults: Ctrl-C, SIGKILL, damaged checkpoints and concurrent runs, each in real subprocesses.

Item 1 of the hardening issue (a Ctrl-C on a comparison with the process backend hung forever)
and the fault half of items 2 and 4.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _wait_for(predicate, timeout: float, proc: subprocess.Popen) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended early (rc {proc.returncode}): {proc.stdout.read()[-3000:]}")
        time.sleep(0.2)
    raise AssertionError("the runs never got going")


_RUN_JOBS = textwrap.dedent("""
    import sys
    from optimizers import jobs as cmp
    out = sys.argv[1]
    jobs = [{"optimizer": "ga", "seed": s, "gait": "straight", "evaluations": 500_000,
             "out": f"{out}/runs/ga/seed_{s}"} for s in range(4)]
    try:
        cmp.run_jobs(jobs, "process", 2)
    except cmp.JobsInterrupted as exc:
        print("INTERRUPTED", exc, flush=True)
        sys.exit(130)
""")


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_on_process_jobs_stops_them_all_within_10_s(tmp_path, presses):
    """The terminal's Ctrl-C (SIGINT to the whole process group) on two running jobs: the parent
    and both workers end within 10 s, the first press after every run saved its checkpoint."""
    proc = subprocess.Popen([sys.executable, "-c", _RUN_JOBS, str(tmp_path)], env=_env(), start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    runs = [tmp_path / "runs" / "ga" / f"seed_{s}" for s in range(2)]
    try:
        _wait_for(lambda: all((r / "checkpoint.npz").is_file() for r in runs), 240, proc)
        t0 = time.monotonic()
        for _ in range(presses):
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.05)
        out, _ = proc.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert took < 10
    deadline = time.monotonic() + 5
    while _group_alive(proc.pid) and time.monotonic() < deadline:  # no worker left behind
        time.sleep(0.1)
    assert not _group_alive(proc.pid)
    if presses == 1:
        assert proc.returncode == 130 and "INTERRUPTED stopped by signal SIGINT; 0 of 4 runs finished" in out, out
        assert not (tmp_path / "runs" / "ga" / "seed_2").exists()  # no new job started after the stop
        assert all(not (r / ".lock").exists() for r in runs)  # each run released its folder


_FIT = textwrap.dedent("""
    import sys
    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig, run_protocol
    cfg = RunConfig(gait="straight", seed=5, settings=GASettings(population=60, generations=8))
    run_protocol(cfg, sys.argv[1], resume=sys.argv[2] == "1", progress=False, figures=False)
""")


def _result_core(path: Path) -> dict:
    r = json.loads(path.read_text())
    return {"genome": r["genome"], "evaluations": r["evaluations"], "error": r["relative_error_full_network"],
            "stages": [{k: v for k, v in s.items() if k != "seconds"} for s in r["stages"]],
            "limit_cycle": r["limit_cycle"]}


def test_sigkill_at_random_generations_then_resume_gives_the_uninterrupted_result(tmp_path):
    """Five or more SIGKILLs, each after a random number of checkpoints, with a resume after
    each: the final result equals an uninterrupted run's (genome, every stage's error and
    history, evaluations). Each kill leaves a stale lock that the next run takes over."""
    import random

    env = _env()
    ref = subprocess.run([sys.executable, "-c", _FIT, str(tmp_path / "ref"), "0"], env=env, capture_output=True,
                         text=True, timeout=300)
    assert ref.returncode == 0, ref.stderr[-2000:]
    out = tmp_path / "killed"
    rng = random.Random(17)
    kills = 0
    while True:
        checkpoints = list(out.glob("checkpoint.*"))
        resume = bool(checkpoints)
        proc = subprocess.Popen([sys.executable, "-c", _FIT, str(out), "1" if resume else "0"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if kills >= 5:
            assert proc.wait(timeout=300) == 0, proc.stderr.read()[-2000:]
            break
        wanted, seen, last = rng.randint(1, 6), 0, None
        while proc.poll() is None and seen < wanted:  # count checkpoint writes, then kill
            stamp = _newest_mtime(out.glob("checkpoint.*"))
            if stamp is not None and stamp != last:
                seen, last = seen + (last is not None or not resume), stamp
            time.sleep(0.01)
        if proc.poll() is not None:  # finished before the kill: start over with a fresh folder
            assert proc.returncode == 0, proc.stderr.read()[-2000:]
            pytest.fail(f"the run finished after {kills} kills; give it more generations")
        proc.kill()
        proc.wait()
        kills += 1
    assert kills >= 5
    assert _result_core(out / "result.json") == _result_core(tmp_path / "ref" / "result.json")


def _newest_mtime(paths) -> int | None:
    """Newest modification time of ``paths``, skipping a file renamed away meanwhile (an atomic
    write's temporary file); None when there is none."""
    stamps = []
    for f in paths:
        try:
            stamps.append(f.stat().st_mtime_ns)
        except FileNotFoundError:
            continue
    return max(stamps, default=None)


_FIT_CLI = textwrap.dedent("""
    import sys
    from optimizers.ga import GASettings
    from optimizers.outdir import OutputError
    from optimizers.protocol import RunConfig, run_protocol
    cfg = RunConfig(gait="straight", seed=int(sys.argv[2]), settings=GASettings(population=20, generations=4))
    try:
        run_protocol(cfg, sys.argv[1], progress=False, figures=False)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
""")


def test_two_concurrent_runs_into_one_folder_one_refuses(tmp_path):
    procs = [subprocess.Popen([sys.executable, "-c", _FIT_CLI, str(tmp_path), str(seed)], env=_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for seed in (1, 2)]
    outcomes = sorted((p.wait(timeout=300), p.stderr.read()) for p in procs)
    (ok, _), (refused, message) = outcomes
    assert ok == 0 and refused == 2, outcomes
    # refused at the start (the lock), or, had the first already finished, by its result
    assert "is in use by pid" in message or "already holds a run" in message, message
    assert json.loads((tmp_path / "result.json").read_text())["seed"] in (1, 2)


# ---------------------------------------------------------------- through the nao-cpg command

def _nao_cpg(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "optimizers", *args], env=_env(), capture_output=True, text=True,
                          timeout=timeout)


def test_ctrl_c_on_compare_ends_within_10_s_with_the_finished_summary_and_the_resume_command(tmp_path):
    out = tmp_path / "c"
    cmd = [sys.executable, "-m", "optimizers", "compare", "--evaluations", "500000", "--seeds", "0", "1",
           "--optimizers", "ga", "random", "--workers", "2", "--backend", "process", "--out", str(out)]
    proc = subprocess.Popen(cmd, env=_env(), start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        _wait_for(lambda: len(list(out.glob("runs/*/seed_*/checkpoint.npz"))) >= 2, 240, proc)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        text, _ = proc.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert took < 10 and proc.returncode == 130, text
    assert "0 of 4 runs finished; resume with: nao-cpg compare" in text and text.rstrip().endswith("--resume"), text
    assert not _group_alive(proc.pid) or time.sleep(3) or not _group_alive(proc.pid)
    # a new compare into the folder refuses; the resume command is accepted
    again = _nao_cpg(*cmd[3:])
    assert again.returncode == 2 and "already holds runs" in again.stderr and "--resume" in again.stderr


def test_compare_resumed_after_ctrl_c_gives_the_uninterrupted_records(tmp_path):
    """An interrupted compare (serial backend, Ctrl-C after a few checkpoints), then --resume:
    summary.json's runs equal an uninterrupted compare's (seconds aside)."""
    common = ["compare", "--evaluations", "1500", "--seeds", "0", "1", "--optimizers", "ga", "random",
              "--backend", "serial"]
    ref = _nao_cpg(*common, "--out", str(tmp_path / "ref"))
    assert ref.returncode == 0, ref.stderr[-2000:]
    out = tmp_path / "int"
    proc = subprocess.Popen([sys.executable, "-m", "optimizers", *common, "--out", str(out)], env=_env(),
                            start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _wait_for(lambda: len(list(out.glob("runs/*/seed_*/record.json"))) >= 1
              and len(list(out.glob("runs/*/seed_*/checkpoint.npz"))) >= 2, 240, proc)
    os.killpg(proc.pid, signal.SIGINT)
    text, _ = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the comparison finished before the Ctrl-C landed")
    assert proc.returncode == 130, text
    partial = json.loads((out / "summary.json").read_text())
    assert partial["interrupted"] is True and partial["unfinished"]
    resumed = _nao_cpg(*common, "--out", str(out), "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]

    def runs(folder):
        return [{k: v for k, v in r.items() if k not in ("seconds", "out")}
                for r in json.loads((folder / "summary.json").read_text())["runs"]]

    assert runs(out) == runs(tmp_path / "ref")


def _fit(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return _nao_cpg("fit", "--seed", "2", "--population", "10", "--generations", "2", "--no-figures", "--no-progress",
                    "--out", str(out), *extra)


@pytest.mark.parametrize("damage", ["truncated", "bit-flipped", "foreign"])
def test_a_damaged_or_foreign_checkpoint_is_a_one_line_error_naming_it(tmp_path, damage):
    import numpy as np

    first = _fit(tmp_path, "--plan", "joint")
    assert first.returncode == 0, first.stderr[-2000:]
    path = tmp_path / "checkpoint.npz"
    data = bytearray(path.read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 2]
    elif damage == "bit-flipped":
        data[len(data) // 3] ^= 0x10
    else:
        buffer = __import__("io").BytesIO()
        np.savez(buffer, weights=np.arange(5.0))
        data = bytearray(buffer.getvalue())
    path.write_bytes(bytes(data))
    again = _fit(tmp_path, "--plan", "joint", "--resume")
    assert again.returncode == 2, again.stderr
    lines = again.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in again.stderr, again.stderr
    assert str(path) in lines[0] and "not a usable checkpoint" in lines[0], lines[0]


def test_a_job_whose_record_landed_with_the_signal_counts_as_finished(tmp_path, monkeypatch):
    """The race the Ctrl-C test can hit: a run writes its record.json, the signal lands before the
    parent has taken the record; the interrupted command's summary still holds it (resume reuses it)."""
    import argparse

    from optimizers import jobs as jobs_module
    from optimizers.commands import _args
    from optimizers.results import write_json

    jobs = [{"optimizer": "ga", "seed": s, "out": str(tmp_path / f"seed_{s}")} for s in (0, 1)]
    record = {"optimizer": "ga", "seed": 0, "final_error": 0.1}

    def interrupted(js, *a, **k):
        write_json(Path(js[0]["out"]) / jobs_module.RECORD_NAME, {"job": jobs_module.job_identity(js[0]), "record": record})
        raise jobs_module.JobsInterrupted([None, None], signal.SIGINT)

    monkeypatch.setattr(jobs_module, "run_jobs", interrupted)
    args = argparse.Namespace(resume=False, overwrite=False, allow_out_of_range=False)
    monkeypatch.setattr(_args, "recorded_command", lambda a: "nao-cpg compare")
    finished, code = _args.run_jobs_cli(jobs, args, tmp_path, "serial", 1, None)
    assert finished == [record] and code == 128 + signal.SIGINT
