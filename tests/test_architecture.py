"""The house rules, read from the source's import lines and syntax trees (no module is imported
to check them, except the optimizer registry for its names)."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("nao_cpg_env", "optimizers")
STDLIB = set(sys.stdlib_module_names) | {"__future__"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    """Every module of the two packages: dotted name -> file."""
    return {_module_name(p): p for top in PACKAGES for p in sorted((ROOT / top).rglob("*.py"))
            if "__pycache__" not in p.parts}


MODULES = _sources()


def _python_files() -> list[Path]:
    skip = {".git", "__pycache__", "build", "dist", ".venv", "venv", "results", "runs"}
    return [p for p in sorted(ROOT.rglob("*.py")) if not skip & set(p.relative_to(ROOT).parts)]


def _imports(name: str, path: Path) -> list[tuple[str, int]]:
    """(imported module, line) of every import statement in the module, anywhere in it (module
    level or inside a function), relative imports resolved; ``from pkg import sub`` names the
    submodule ``pkg.sub`` when there is one."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.append((sub if sub in MODULES else target, node.lineno))
    return found


def _top(module: str) -> str:
    return module.split(".")[0]


def test_the_source_tree_is_found():
    assert {"nao_cpg_env.cpg.network", "nao_cpg_env.envs.nao_cpg", "optimizers.registry",
            "optimizers.commands"} <= set(MODULES)


def test_cpg_modules_import_only_numpy_numba_the_standard_library_and_their_own_package():
    allowed = {"numpy", "numba"} | STDLIB
    bad = [f"{name}:{line} imports {target}"
           for name, path in MODULES.items() if name == "nao_cpg_env.cpg" or name.startswith("nao_cpg_env.cpg.")
           for target, line in _imports(name, path)
           if not (target == "nao_cpg_env.cpg" or target.startswith("nao_cpg_env.cpg.") or _top(target) in allowed)]
    assert not bad, "cpg modules may import only numpy, numba, the standard library and nao_cpg_env.cpg:\n" + "\n".join(bad)


def test_nao_cpg_env_never_imports_optimizers():
    bad = [f"{name}:{line} imports {target}" for name, path in MODULES.items() if _top(name) == "nao_cpg_env"
           for target, line in _imports(name, path) if _top(target) == "optimizers"]
    assert not bad, "\n".join(bad)


def _graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (a module's own packages, which Python imports
    before it anyway, left out)."""
    graph = {}
    for name, path in MODULES.items():
        ancestors = {".".join(name.split(".")[:k]) for k in range(1, name.count(".") + 1)}
        graph[name] = {t for t, _ in _imports(name, path) if t in MODULES and t != name and t not in ancestors}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_among_the_modules():
    cycles = _cycles(_graph())
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_reference_and_targets_import_in_one_direction():
    graph = _graph()
    reference = {m for m in MODULES if m.startswith("nao_cpg_env.reference")}
    assert not graph["nao_cpg_env.targets"] & reference


def _is_sys_path_edit(node: ast.AST) -> bool:
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
            and node.func.attr in ("insert", "append", "extend")
            and isinstance(node.func.value, ast.Attribute) and node.func.value.attr == "path"
            and isinstance(node.func.value.value, ast.Name) and node.func.value.value.id == "sys")


def test_no_file_edits_sys_path():
    bad = [f"{p.relative_to(ROOT)}:{node.lineno}" for p in _python_files()
           for node in ast.walk(ast.parse(p.read_text(), filename=str(p))) if _is_sys_path_edit(node)]
    assert not bad, "sys.path edited (install the package, or pass PYTHONPATH to a subprocess):\n" + "\n".join(bad)


def test_no_test_loads_a_script_file():
    loaders = {"spec_from_file_location", "run_path", "SourceFileLoader"}
    bad = []
    for p in sorted((ROOT / "tests").rglob("*.py")):
        for node in ast.walk(ast.parse(p.read_text(), filename=str(p))):
            name = getattr(node, "attr", None) or getattr(node, "id", None)
            if isinstance(node, (ast.Attribute, ast.Name)) and name in loaders:
                bad.append(f"{p.relative_to(ROOT)}:{node.lineno} uses {name}")
    assert not bad, "tests import package modules, never script files:\n" + "\n".join(bad)


def _string_constants(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return [e.value for e in node.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)]
    return []


#: What a variable holding an optimizer's name is called (``optimizer``, ``opt``, ``name``, ``base``,
#: ``algo``, ...); a setting that happens to share a value with a name (CMA-ES's ``x0 == "random"``)
#: is not such a branch.
_NAME_HOLDER = re.compile(r"optimi[sz]er|^opt$|^name$|^base$|^algo|^method$|^text$|^variant$")


def _name_branches(tree: ast.AST, names: set[str]) -> list[tuple[int, list[str]]]:
    """(line, names) of every comparison of a name-holding variable with optimizer-name literals."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            sides = (node.left, *node.comparators)
            literals = {v for side in sides for v in _string_constants(side)} & names
            holders = {getattr(n, "id", None) or getattr(n, "attr", None) for side in sides for n in ast.walk(side)
                       if isinstance(n, (ast.Name, ast.Attribute))}
            if literals and any(h and _NAME_HOLDER.search(h) for h in holders):
                out.append((node.lineno, sorted(literals)))
        elif isinstance(node, ast.Match):
            subject = {getattr(n, "id", None) or getattr(n, "attr", None) for n in ast.walk(node.subject)}
            cases = {c.value for case in node.cases for c in ast.walk(case.pattern)
                     if isinstance(c, ast.Constant) and isinstance(c.value, str)} & names
            if cases and any(h and _NAME_HOLDER.search(h) for h in subject):
                out.append((node.lineno, sorted(cases)))
    return out


def test_no_branch_on_an_optimizer_name_outside_the_registry():
    from optimizers import registry

    names = set(registry.names()) | {f"{n}-joint" for n in registry.names()}
    bad = [f"{name}:{line} compares with optimizer name(s) {hits}" for name, path in MODULES.items()
           if name != "optimizers.registry"
           for line, hits in _name_branches(ast.parse(path.read_text(), filename=str(path)), names)]
    assert not bad, "choose optimizers through optimizers.registry, not by name:\n" + "\n".join(bad)


@pytest.mark.parametrize("source, expected", [
    ('if optimizer == "ga":\n    pass\n', True),
    ('if name in ("cmaes", "random"):\n    pass\n', True),
    ('if args.optimizer != "cmaes-joint":\n    pass\n', True),
    ('match base:\n    case "ga":\n        pass\n', True),
    ('if gait == "straight":\n    pass\n', False),
    ('if settings.x0 == "random":\n    pass\n', False),
])
def test_the_optimizer_name_check_sees_branches_on_names(source, expected):
    assert bool(_name_branches(ast.parse(source), {"ga", "cmaes", "random", "cmaes-joint"})) is expected


def test_optimizers_use_only_public_names_of_nao_cpg_env():
    bad = []
    for name, path in MODULES.items():
        if _top(name) != "optimizers":
            continue
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and node.module and _top(node.module) == "nao_cpg_env":
                private = [a.name for a in node.names if a.name.startswith("_") and not a.name.endswith("__")]
                private += [part for part in node.module.split(".") if part.startswith("_")]
                if private:
                    bad.append(f"{name}:{node.lineno} imports {private} from {node.module}")
            elif isinstance(node, ast.Import):
                bad += [f"{name}:{node.lineno} imports {a.name}" for a in node.names
                        if _top(a.name) == "nao_cpg_env" and any(p.startswith("_") for p in a.name.split("."))]
    assert not bad, "\n".join(bad)
