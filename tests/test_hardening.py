"""Bad input refused with a clear error, results never lost silently, memory bounded.

Each test here failed before the hardening pass (issue "Hardening", items 2-6); the fault
tests (kills, damaged checkpoints, concurrent runs, Ctrl-C) are in ``test_faults.py``.
"""

from __future__ import annotations

import argparse
import builtins
import errno
import io
import json
import os
import pickle
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.nao_facts import joint_fact
from nao_cpg_env.reference import load_reference
from optimizers.bench.faults import slow_reference

ROOT = Path(__file__).resolve().parent.parent


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _write_reference(path: Path, time_scale: float = 1.0, edit=None, prefix: str = "") -> Path:
    """The shipped straight reference (12 leg joints) with its time multiplied by ``time_scale``;
    ``edit(angles)`` may change the angles in place."""
    ref = load_reference("straight")
    angles = ref.angles.copy()
    if edit is not None:
        edit(angles)
    lines = ["time," + ",".join(ref.joint_names)]
    lines += [f"{t * time_scale:.6f}," + ",".join(f"{a:.6f}" for a in row) for t, row in zip(ref.time, angles)]
    path.write_text(prefix + "\n".join(lines) + "\n", encoding="utf-8")
    return path


# ---------------------------------------------------------------- references (items 3, 5, 6)

def test_time_in_milliseconds_is_refused_with_a_hint(tmp_path):
    path = _write_reference(tmp_path / "ms.csv", time_scale=1000.0)
    with pytest.raises(ValueError, match=r"ms\.csv.*milliseconds"):
        load_reference(path, period=3.0)


@pytest.mark.parametrize("period, words", [(3000.0, "milliseconds"), (0.001, "outside"), (25.0, "outside")])
def test_periods_outside_the_plausible_range_are_refused(period, words):
    from nao_cpg_env.reference.loader import PERIOD_RANGE
    from optimizers.fitness import load_periodic_reference

    assert PERIOD_RANGE[0] <= 3.0 <= PERIOD_RANGE[1]
    with pytest.raises(ValueError, match=f"period {period:g} s.*{words}"):
        load_periodic_reference("straight", period=period)


def test_angles_outside_the_nao_joint_ranges_name_joint_row_and_value(tmp_path):
    from nao_cpg_env.reference.loader import JOINT_RANGE_MARGIN

    knee = LEG_JOINTS.index("LKneePitch")
    upper = joint_fact("LKneePitch")["upper"]  # the facts table, not a retyped number

    def bend(angles):
        angles[41, knee] = 4.0  # between pi and 2 pi: passed the old degrees check

    path = _write_reference(tmp_path / "knee.csv", edit=bend)
    with pytest.raises(ValueError, match=r"row 43, joint LKneePitch: angle 4 rad outside.*allow_out_of_range"):
        load_reference(path)
    assert load_reference(path, allow_out_of_range=True).angles[41, knee] == 4.0
    # inside the margin is accepted: sensor noise past a limit is not an error
    inside = upper + 0.5 * JOINT_RANGE_MARGIN

    def graze(angles):
        angles[41, knee] = inside

    assert load_reference(_write_reference(tmp_path / "graze.csv", edit=graze)).angles[41, knee] == pytest.approx(inside)


def test_degrees_are_named_as_degrees(tmp_path):
    knee = LEG_JOINTS.index("LKneePitch")

    def degrees(angles):
        angles[:, knee] = np.rad2deg(angles[:, knee])

    with pytest.raises(ValueError, match="LKneePitch.*degrees instead of radians"):
        load_reference(_write_reference(tmp_path / "deg.csv", edit=degrees))

    def small_degrees(angles):  # 3.5 degrees read as radians: above pi, below 2 pi
        angles[:, knee] = 3.5

    with pytest.raises(ValueError, match="LKneePitch: angle 3.5 rad outside.*degrees instead of radians"):
        load_reference(_write_reference(tmp_path / "deg2.csv", edit=small_degrees))


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = _write_reference(tmp_path / "bom.csv", prefix="\ufeff")
    assert path.read_bytes()[:3] == b"\xef\xbb\xbf"
    ref = load_reference(path)
    np.testing.assert_allclose(ref.angles, load_reference("straight").angles, atol=1e-6)


def test_directory_binary_and_unreadable_files_are_named(tmp_path, monkeypatch):
    (tmp_path / "folder.csv").mkdir()
    with pytest.raises(IsADirectoryError, match="folder.csv is a directory"):
        load_reference(tmp_path / "folder.csv")
    binary = tmp_path / "model.csv"
    binary.write_bytes(b"PK\x03\x04" + bytes(range(256)) * 4)
    with pytest.raises(ValueError, match=r"model\.csv: a binary file"):
        load_reference(binary)
    latin = tmp_path / "latin.csv"
    latin.write_bytes(b"time,LHipPitch\n0.0,\xe9\xff\n")
    with pytest.raises(ValueError, match=r"latin\.csv: not a UTF-8 text"):
        load_reference(latin)
    good = _write_reference(tmp_path / "locked.csv")
    real = Path.read_bytes

    def denied(self):
        if self == good:
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", denied)  # (the tests may run as root, where chmod does not bite)
    with pytest.raises(PermissionError, match=r"locked\.csv cannot be read \(permission denied\)"):
        load_reference(good)


def test_an_existing_file_is_read_as_a_file_not_a_gait_name(tmp_path, monkeypatch):
    _write_reference(tmp_path / "mylog.txt")
    monkeypatch.chdir(tmp_path)
    ref = load_reference("mylog.txt")
    assert ref.name == "mylog" and ref.angles.shape[1] == 12
    with pytest.raises(FileNotFoundError, match="unknown reference 'nolog'"):
        load_reference("nolog")


# ---------------------------------------------------------------- memory (item 3)

_MEMORY_RUN = textwrap.dedent("""
    import json, resource, sys
    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig, run_protocol
    cfg = RunConfig(gait="straight", reference=sys.argv[1], seed=0, plan="joint", phase="free",
                    settings=GASettings(population=4, generations=1))
    result = run_protocol(cfg, sys.argv[2], progress=False, figures=False)
    print(json.dumps({"peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                      "period": result["reference"]["period"], "limit_cycle": result["limit_cycle"]["duration"]}))
""")


def test_a_long_slow_reference_stays_within_the_documented_memory_bound(tmp_path):
    """A 30-minute reference at the slowest plausible period: the run's peak memory above the
    same run on the shipped reference stays under 8 x the CSV's size + 16 MB (docs/hardening.md);
    before, the text rows were kept as Python strings and the limit cycle stacked one shifted
    window per time step of the period."""
    from nao_cpg_env.reference.loader import PERIOD_RANGE

    slow = slow_reference(tmp_path / "slow.csv", period=PERIOD_RANGE[1], minutes=30)
    peaks = {}
    for name, ref in (("shipped", "straight"), ("slow", str(slow))):
        proc = subprocess.run([sys.executable, "-c", _MEMORY_RUN, ref, str(tmp_path / name)], env=_env(),
                              capture_output=True, text=True, timeout=400)
        assert proc.returncode == 0, proc.stderr[-2000:]
        peaks[name] = json.loads(proc.stdout.strip().splitlines()[-1])
    assert peaks["slow"]["period"] == pytest.approx(PERIOD_RANGE[1], rel=1e-3)
    extra_mb = (peaks["slow"]["peak_kb"] - peaks["shipped"]["peak_kb"]) / 1024
    bound_mb = 8 * slow.stat().st_size / 2**20 + 16
    assert extra_mb < bound_mb, (extra_mb, bound_mb)


def test_the_limit_cycle_best_shift_error_is_built_in_bounded_chunks():
    from optimizers.fitness import FitWindow, load_periodic_reference
    from optimizers.protocol import network_for
    from optimizers.results import best_shift_error
    from nao_cpg_env.metrics import relative_error

    net = network_for("straight")
    window = FitWindow.build(net, load_periodic_reference("straight"), (10.0, 15.0), 0.01)
    y = window.target(0.37) + 0.01 * np.sin(np.arange(window.times.size))[:, None]
    # independent truth: the error at every candidate shift, one at a time
    direct = min(float(np.mean(relative_error(y, window.target(d)))) for d in window.shift_candidates())
    for chunk in (1, 7 * y.size * 8, 1 << 30):
        assert best_shift_error(y, window, chunk_bytes=chunk) == pytest.approx(direct, rel=1e-9)


# ---------------------------------------------------------------- numbers and genomes (item 5)

def test_complex_genomes_and_actions_are_refused():
    from nao_cpg_env.networks import paper_genome, paper_network
    from nao_cpg_env.envs.nao_cpg import check_action

    net = paper_network("straight")
    g = paper_genome("straight").astype(complex)
    g[5] += 0.25j
    with pytest.raises(ValueError, match=f"gene {net.gene_names[5]!r} is complex"):
        net.validate(g)
    with pytest.raises(ValueError, match="action must be real numbers.*index 1"):
        check_action(np.array([0.0, 0.5j, 0.0]), (3,))


@pytest.mark.parametrize("kwargs", [{"mutation_rate": float("nan")}, {"crossover_rate": float("nan")},
                                    {"crossover_rate": 1.5}, {"mutation_rate": float("inf")},
                                    {"selective_pressure": float("nan")}])
def test_ga_settings_refuse_nan_and_out_of_range_rates(kwargs):
    from optimizers.ga import GASettings

    with pytest.raises(ValueError, match=next(iter(kwargs)).split("_")[0]):
        GASettings(**kwargs)


def test_argument_types_reject_nan_inf_ranges_and_bad_pairs():
    from optimizers.commands import _types as t

    parser = argparse.ArgumentParser(prog="x", exit_on_error=False)
    parser.add_argument("--period", type=t.finite_float(0.3, 20.0))
    parser.add_argument("--evaluations", type=t.positive_int)
    parser.add_argument("--seeds", type=t.seed, nargs="+")
    parser.add_argument("--set", type=t.key_value, action="append", default=[])
    args = parser.parse_args(["--period", "3", "--evaluations", "100", "--seeds", "0", "4",
                              "--set", "ga.population=50", "--set", "cmaes.restarts=bipop"])
    assert (args.period, args.evaluations, args.seeds) == (3.0, 100, [0, 4])
    assert args.set == [("ga.population", 50), ("cmaes.restarts", "bipop")]
    for argv, word in ((["--period", "nan"], "finite"), (["--period", "inf"], "finite"),
                       (["--period", "0.001"], "outside"), (["--period", "abc"], "not a number"),
                       (["--evaluations", "0"], "must be >= 1"), (["--evaluations", "2.5"], "not an integer"),
                       (["--seeds", "-1"], "seeds are integers >= 0"), (["--set", "ga.population"], "KEY=VALUE"),
                       (["--set", "ga.mutation_rate=.nan"], "finite"), (["--set", "=3"], "KEY=VALUE")):
        with pytest.raises(argparse.ArgumentError, match=word):
            parser.parse_args(argv)


def test_setting_types_are_checked_against_the_settings_class():
    from optimizers.commands._types import check_setting_types
    from optimizers.ga import GASettings

    check_setting_types({"population": 50, "mutation_rate": 1, "stall_generations": None}, GASettings, "GA")
    with pytest.raises(ValueError, match="population='abc': expected an integer"):
        check_setting_types({"population": "abc"}, GASettings, "GA")
    with pytest.raises(ValueError, match="population=2.5"):
        check_setting_types({"population": 2.5}, GASettings, "GA")


def test_interrupted_pickles_across_processes():
    import signal

    from optimizers.checkpoint import Interrupted
    from optimizers.jobs import JobsInterrupted

    exc = pickle.loads(pickle.dumps(Interrupted(signal.SIGINT)))
    assert isinstance(exc, Interrupted) and exc.signum == signal.SIGINT and "SIGINT" in str(exc)
    jobs = pickle.loads(pickle.dumps(JobsInterrupted([{"seed": 0}, None], signal.SIGTERM)))
    assert jobs.records == [{"seed": 0}, None] and "1 of 2 runs finished" in str(jobs)


# ---------------------------------------------------------------- output folders (item 4)

def test_a_second_run_into_a_locked_folder_refuses_and_a_stale_lock_is_taken(tmp_path):
    from optimizers.outdir import LOCK_NAME, OutputBusy, RunLock

    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent("""
        import sys, time
        from optimizers.outdir import RunLock
        with RunLock(sys.argv[1]):
            print("locked", flush=True)
            time.sleep(60)
    """), str(tmp_path)], env=_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OutputBusy, match=f"in use by pid {holder.pid} on {socket.gethostname()}"):
            RunLock(tmp_path).acquire()
    finally:
        holder.kill()
        holder.wait()
    # the holder died without releasing: its lock is stale (dead pid on this host) and is taken over
    assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == holder.pid
    with RunLock(tmp_path):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_lock_seen_between_its_creation_and_its_record_names_its_holder(tmp_path):
    # the holder creates the file and writes its record a moment later: a run arriving in between waits for it
    import threading

    from optimizers.outdir import LOCK_NAME, OutputBusy, RunLock

    lock = tmp_path / LOCK_NAME
    lock.touch()
    record = {"pid": 424242, "host": "elsewhere", "started": "2026-01-01T00:00:00"}
    writer = threading.Timer(0.2, lambda: lock.write_text(json.dumps(record)))
    writer.start()
    try:
        with pytest.raises(OutputBusy, match="in use by pid 424242 on elsewhere"):
            RunLock(tmp_path).acquire()
    finally:
        writer.join()


def _tiny_run(out: Path, **kwargs):
    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig, run_protocol

    cfg = RunConfig(gait="straight", seed=0, plan="joint", phase="free", settings=GASettings(population=4, generations=1))
    return run_protocol(cfg, out, progress=False, figures=False, **kwargs)


def test_a_finished_run_is_not_replaced_without_resume_or_overwrite(tmp_path):
    from optimizers.outdir import OutputError

    first = _tiny_run(tmp_path)
    before = (tmp_path / "result.json").read_text()
    with pytest.raises(OutputError, match="already holds a run.*--resume.*--overwrite"):
        _tiny_run(tmp_path)
    assert (tmp_path / "result.json").read_text() == before
    assert _tiny_run(tmp_path, resume=True)["genome"] == first["genome"]
    assert _tiny_run(tmp_path, overwrite=True)["genome"] == first["genome"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no lock, no temp files


class _FullDisk:
    """A writable file whose writes fail as on a full disk."""

    def __init__(self, fh):
        self._fh = fh

    def write(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    def __getattr__(self, name):
        return getattr(self._fh, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._fh.close()

    def __iter__(self):
        return iter(self._fh)


def _full_disk(monkeypatch, names: tuple[str, ...]):
    """Writes to files whose name contains one of ``names`` fail with ENOSPC (open, Path.open)."""
    real = builtins.open

    def fake_open(file, mode="r", *args, **kwargs):
        fh = real(file, mode, *args, **kwargs)
        if any(c in mode for c in "wax+") and any(n in os.fspath(file) for n in names):
            return _FullDisk(fh)
        return fh

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(io, "open", fake_open)


def test_a_failed_write_leaves_the_previous_files_intact_and_says_so(tmp_path, monkeypatch):
    from nao_cpg_env.atomic import WriteError
    from optimizers.protocol import network_for
    from optimizers.results import write_json, write_tables
    from nao_cpg_env.networks import paper_genome

    net = network_for("straight")
    write_tables(tmp_path, net, paper_genome("straight"), "before")
    write_json(tmp_path / "result.json", {"genome": [1.0, 2.0]})
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert all(before.values())
    _full_disk(monkeypatch, ("inhibition", "result"))
    with pytest.raises(WriteError, match=r"could not write .*inhibition\.csv: the disk is full; the previous file is left unchanged"):
        write_tables(tmp_path, net, 1.01 * paper_genome("straight"), "after")
    with pytest.raises(WriteError, match=r"result\.json: the disk is full; the previous file is left unchanged"):
        write_json(tmp_path / "result.json", {"genome": [3.0]})
    monkeypatch.undo()
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after["inhibition.csv"] == before["inhibition.csv"] and after["result.json"] == before["result.json"]
    assert set(after) == set(before)  # no temporary file left behind


# ---------------------------------------------------------------- the commands' rough edges (items 5, 6)

@pytest.mark.parametrize("argv, words", [
    (["compare", "--set", "ga.population=abc"], "population='abc': expected an integer"),
    (["fit", "--out", "/proc/no/such/folder", "--population", "4", "--generations", "1"], "cannot create the output folder"),
    (["fit", "--reference", "assets", "--population", "4", "--generations", "1"], "is a directory"),
])
def test_bad_command_input_is_one_line_with_exit_2(argv, words, capsys, tmp_path, monkeypatch):
    from optimizers.commands import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "assets").mkdir()
    assert main(argv + (["--out", str(tmp_path / "o")] if argv[0] == "compare" else [])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


@pytest.mark.parametrize("argv, words", [
    (["reproduce", "--seeds", "-1"], "seeds are integers >= 0"),
    (["compare", "--set", "ga.mutation_rate=.nan"], "not a finite number"),
    (["fit", "--period", "0.001"], "outside [0.3, 20]"),
    (["fit", "--walk-cycles", "0"], "must be >= 1"),
    (["compare", "--evaluations", "0"], "must be >= 1"),
    (["fit", "--fit-window", "10", "nan"], "finite"),
    (["train-residual", "--timesteps", "-5"], "must be >= 1"),
    (["walk", "--cycles", "2.5"], "not an integer"),
])
def test_bad_numbers_stop_at_parse_time(argv, words, capsys):
    from optimizers.commands import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and words in capsys.readouterr().err
