"""The wheel ships every package of the source tree and the assets folder."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _config() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["tool"]["setuptools"]


def test_every_source_package_is_listed():
    on_disk = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("nao_cpg_env", "optimizers")
        for p in (ROOT / top).rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    listed = set(_config()["packages"])
    assert on_disk - listed == set(), f"packages missing from pyproject.toml: {sorted(on_disk - listed)}"


def test_assets_are_mapped_into_the_wheel():
    cfg = _config()
    assert cfg["package-dir"]["nao_cpg_env.assets"] == "assets"
    assert "nao_cpg_env.assets" in cfg["packages"]
    suffixes = {p.suffix for p in (ROOT / "assets").rglob("*") if p.is_file() and p.name != ".keep"}
    globs = cfg["package-data"]["nao_cpg_env.assets"]
    missing = {s for s in suffixes if f"**/*{s}" not in globs}
    assert not missing, f"asset file types not shipped by package-data: {sorted(missing)}"


def test_configs_ship_as_package_data():
    cfg = _config()
    assert cfg["package-dir"]["optimizers.configs"] == "configs" and "optimizers.configs" in cfg["packages"]
    assert {p.suffix for p in (ROOT / "configs").iterdir() if p.is_file()} <= {".yaml"}
    assert cfg["package-data"]["optimizers.configs"] == ["*.yaml"]


def test_the_nao_cpg_command_is_declared():
    with open(ROOT / "pyproject.toml", "rb") as f:
        project = tomllib.load(f)["project"]
    assert project["scripts"]["nao-cpg"] == "optimizers.commands:main"
