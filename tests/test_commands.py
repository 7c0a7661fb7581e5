"""The ``nao-cpg`` command: every subcommand's help, a tiny fit from another folder (in-process
and as ``python -m optimizers``), and one-line user errors with exit status 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from optimizers import commands
from optimizers.commands import main

ROOT = Path(__file__).resolve().parents[1]
NAMES = [m.NAME for m in commands.command_modules()]
#: A staged GA small enough for a test: 8 genomes, one generation per stage.
TINY_FIT = ["fit", "--seed", "1", "--population", "8", "--generations", "1", "--no-progress", "--no-figures"]


def _env() -> dict[str, str]:
    """This process's environment with the source tree first on PYTHONPATH (for subprocesses)."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def test_every_user_job_has_a_subcommand():
    assert {"reproduce", "fit", "compare", "sweep", "walk", "playback", "render", "train-residual",
            "evaluate-residual", "train-genome-rl", "compare-reward", "walking-table", "stage-spread",
            "refine", "demo-cpg"} <= set(NAMES)
    assert len(NAMES) == len(set(NAMES))


@pytest.mark.parametrize("name", NAMES)
def test_each_subcommand_has_help(name, capsys):
    with pytest.raises(SystemExit) as stop:
        main([name, "--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: nao-cpg {name}") and "--" in out


def test_top_level_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert all(name in out for name in NAMES)
    assert main([]) == 2  # no subcommand: the help, and a usage error


def test_tiny_fit_from_another_folder_records_its_nao_cpg_command(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(TINY_FIT + ["--out", "run"]) == 0
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert result["command"] == "nao-cpg " + " ".join(TINY_FIT + ["--out", "run"])
    assert [s["stage"] for s in result["stages"]] == [1, 2, 3, 4, 5]
    assert result["stages"][0]["evaluations"] == 8 + 7  # the population, then one generation of 0.9 x 8 offspring


def test_python_dash_m_optimizers_runs_the_same_fit(tmp_path):
    out = tmp_path / "sub"
    done = subprocess.run([sys.executable, "-m", "optimizers", *TINY_FIT, "--out", str(out)], cwd=tmp_path,
                          env=_env(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    here = json.loads((out / "result.json").read_text())
    # the same command in-process gives the same genome (the fit is seeded)
    assert main(TINY_FIT + ["--out", str(tmp_path / "inproc")]) == 0
    assert json.loads((tmp_path / "inproc" / "result.json").read_text())["genome"] == here["genome"]


@pytest.mark.parametrize("argv, message", [
    (["fit", "--set", "population=abc"], "population='abc' is not an integer"),
    (["fit", "--set", "sigma0=nan", "--optimizer", "cmaes"], "sigma0='nan' is not a finite number"),
    (["fit", "--set", "population"], "expected KEY=VALUE"),
    (["fit", "--reference", "no_such_file.csv"], "no_such_file.csv"),
    (["walk", "--genome", "missing.json"], "no genome file at missing.json"),
    (["sweep", "--config", "missing.yaml"], "no sweep config at missing.yaml"),
    (["stage-spread", "--result", "missing.json", "--stage", "1"], "no file at missing.json"),
    (["refine", "--result", "missing.json", "--stage", "2", "--out", "o"], "no file at missing.json"),
    (["refine", "--result", "missing.json", "--stage", "above-paper", "2", "--out", "o"], "give it alone"),
    (["playback", "--csv", "missing.csv"], "missing.csv"),
])
def test_a_user_error_is_one_line_and_exit_status_2(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("NAO_CPG_DEBUG", raising=False)
    assert main(argv + (["--out", str(tmp_path / "o")] if argv[0] == "fit" else [])) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"nao-cpg {argv[0]}: error: ") and message in err
    assert "Traceback" not in err


def test_a_bad_flag_value_in_a_subprocess_is_one_line_exit_2(tmp_path):
    done = subprocess.run([sys.executable, "-m", "optimizers", "fit", "--evaluations", "2", "--out", str(tmp_path)],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr.strip() == "nao-cpg fit: error: --evaluations must be >= 5 (one per stage), got 2"


def test_an_argparse_error_exits_2_naming_the_flag(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["fit", "--optimizer", "pso"])
    assert stop.value.code == 2 and "--optimizer" in capsys.readouterr().err


def test_refine_refuses_stage_1_by_its_reason(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["refine", "--result", "r.json", "--stage", "1", "--out", "o"])
    assert stop.value.code == 2 and "stage 1 cannot be refined alone" in capsys.readouterr().err


def test_ctrl_c_ends_a_checkpointing_command_once_with_its_resume_command(monkeypatch, capsys):
    from optimizers.commands import fit

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(fit, "run", interrupted)
    assert main(["fit", "--out", "somewhere"]) == 130
    err = capsys.readouterr().err
    assert err.count("interrupted") == 1 and "resume with: nao-cpg fit --out somewhere --resume" in err
