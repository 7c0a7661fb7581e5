"""The optimizer registry: one place where an optimizer is registered with its settings and factory.

In the spirit of DEAP's ``base.Toolbox``: a command, the comparison, a sweep or the reward search
asks the registry for an optimizer by name and never branches on names itself::

    from optimizers import registry

    settings = registry.settings_from("cmaes", evaluations_per_stage=4000, overrides={"sigma0": "0.1"})
    optimizer = registry.create("cmaes", settings, backend)  # a StageOptimizer for StagedRun

An optimizer module registers itself when imported (``register(...)`` at its end). The built-in
ones (``ga``, ``cmaes``, ``random``, ``portfolio``, and ``nevergrad`` when that package is installed) are
imported on first use, so listing :func:`names` stays cheap. See ``docs/optimizers.md``.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, Callable, Mapping

#: Built-in optimizers: name -> module that registers it (imported on first use).
_BUILTIN: dict[str, str] = {
    "ga": "optimizers.ga",
    "cmaes": "optimizers.cmaes",
    "random": "optimizers.random_search",
    "portfolio": "optimizers.portfolio",
}
#: Optional optimizers: name -> (module that registers it, the package it needs).
_OPTIONAL: dict[str, tuple[str, str]] = {
    "nevergrad": ("optimizers.nevergrad_search", "nevergrad"),
}


@dataclass(frozen=True)
class OptimizerSpec:
    """A registered optimizer.

    ``factory(settings, backend, progress=..., **options)`` builds the stage optimizer (an
    :class:`optimizers.base.AskTellOptimizer`, or any :class:`optimizers.staging.StageOptimizer`).
    ``budgeted(evaluations_per_stage, **overrides)`` builds settings that spend that budget per
    stage (default: ``settings_type(evaluations=..., **overrides)``)."""

    name: str
    settings_type: type
    factory: Callable[..., Any]
    label: str
    budgeted: Callable[..., Any] | None = None


_REGISTRY: dict[str, OptimizerSpec] = {}


def register(name: str, settings_type: type, factory: Callable[..., Any], *, label: str | None = None,
             budgeted: Callable[..., Any] | None = None) -> OptimizerSpec:
    """Register (or replace) the optimizer ``name``; ``settings_type`` must be a dataclass."""
    if not name or not name.replace("_", "").replace("-", "").isalnum() or name.endswith("-joint"):
        raise ValueError(f"optimizer name must be letters, digits, '_' or '-' and not end in '-joint', got {name!r}")
    if not dataclasses.is_dataclass(settings_type):
        raise ValueError(f"optimizer {name!r}: settings_type must be a dataclass, got {settings_type!r}")
    spec = OptimizerSpec(name, settings_type, factory, label or name, budgeted)
    _REGISTRY[name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove ``name`` (e.g. a toy optimizer registered by a test)."""
    _REGISTRY.pop(name, None)


def _optional_available(package: str) -> bool:
    return importlib.util.find_spec(package) is not None


def names() -> tuple[str, ...]:
    """Every optimizer that can be used here: the built-ins, the optional ones whose package is
    installed, and any registered at run time (the choices of ``--optimizer``)."""
    found = list(_BUILTIN)
    found += [n for n, (_, package) in _OPTIONAL.items() if _optional_available(package)]
    found += [n for n in _REGISTRY if n not in found]
    return tuple(found)


def get(name: str) -> OptimizerSpec:
    """The spec of ``name``; a ``ValueError`` listing the known names when there is none."""
    if name not in _REGISTRY:
        module = _BUILTIN.get(name)
        if module is None and name in _OPTIONAL:
            module, package = _OPTIONAL[name]
            if not _optional_available(package):
                raise ValueError(f"optimizer {name!r} needs the {package} package: pip install 'nao-cpg[{package}]'")
        if module is not None:
            importlib.import_module(module)
    if name not in _REGISTRY:
        raise ValueError(f"optimizer must be one of {names()}, got {name!r}")
    return _REGISTRY[name]


def label(name: str) -> str:
    """The display name of ``name`` ("CMA-ES" for ``cmaes``)."""
    return get(name).label


def split_plan(name: str) -> tuple[str, str]:
    """``"cmaes-joint"`` -> (``"cmaes"``, ``"joint"``); ``"ga"`` -> (``"ga"``, ``"staged"``): the
    comparison's names, a registered optimizer with ``-joint`` for the unstaged plan."""
    base, plan = (name[: -len("-joint")], "joint") if name.endswith("-joint") else (name, "staged")
    get(base)
    return base, plan


def _field_types(settings_type: type) -> dict[str, Any]:
    hints = typing.get_type_hints(settings_type)
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(settings_type)}


def _parse(name: str, field: str, kind: Any, value: Any) -> Any:
    """``value`` (a string from the command line, or already typed) as the field type ``kind``."""
    def bad(why: str) -> ValueError:
        return ValueError(f"optimizer {name!r}: setting {field}={value!r} {why}")

    origin = typing.get_origin(kind)
    if origin in (typing.Union, types.UnionType):
        options = [k for k in typing.get_args(kind) if k is not type(None)]
        allows_none = len(options) < len(typing.get_args(kind))
        if allows_none and (value is None or (isinstance(value, str) and value.strip().lower() in ("none", "null"))):
            return None
        if len(options) == 1:
            return _parse(name, field, options[0], value)
        raise bad(f"has an unsupported type {kind}")
    if kind is bool:
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if text in ("true", "yes", "1", "on"):
            return True
        if text in ("false", "no", "0", "off"):
            return False
        raise bad("is not a boolean (true / false)")
    if kind is int:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise bad("is not an integer")
        try:
            return int(value) if not isinstance(value, str) else int(value.strip())
        except (TypeError, ValueError):
            raise bad("is not an integer") from None
    if kind is float:
        if isinstance(value, bool):
            raise bad("is not a number")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise bad("is not a number") from None
        if not math.isfinite(number):
            raise bad("is not a finite number")
        return number
    if kind is str:
        if not isinstance(value, str):
            raise bad("is not a string")
        return value
    return value


def parse_overrides(name: str, overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    """``overrides`` (``{"sigma0": "0.1"}``) parsed into ``name``'s settings field types; a
    ``ValueError`` names the optimizer, the field and the bad value."""
    spec = get(name)
    kinds = _field_types(spec.settings_type)
    parsed = {}
    for key, value in dict(overrides or {}).items():
        if key not in kinds:
            raise ValueError(f"{key!r} is not a {spec.label} setting (the {spec.label} has no setting of that name; "
                             f"known: {sorted(kinds)})")
        parsed[key] = _parse(name, key, kinds[key], value)
    return parsed


def settings_from(name: str, evaluations_per_stage: int | None = None,
                  overrides: Mapping[str, Any] | None = None) -> Any:
    """The settings of optimizer ``name``: its defaults with ``overrides`` (strings are parsed into
    the field types), and with ``evaluations_per_stage`` a budget of that many evaluations per
    stage (through the optimizer's ``budgeted``). Bad input is a one-line ``ValueError`` that
    names the optimizer and the setting."""
    spec = get(name)
    parsed = parse_overrides(name, overrides)
    try:
        if evaluations_per_stage is None:
            return spec.settings_type(**parsed)
        if evaluations_per_stage < 1:
            raise ValueError(f"evaluations per stage must be >= 1, got {evaluations_per_stage}")
        if spec.budgeted is not None:
            return spec.budgeted(int(evaluations_per_stage), **parsed)
        return spec.settings_type(**{"evaluations": int(evaluations_per_stage), **parsed})
    except TypeError as exc:  # e.g. a settings type without an ``evaluations`` field
        raise ValueError(f"optimizer {name!r}: {exc}") from None
    except ValueError as exc:
        message = str(exc)
        raise ValueError(message if name in message or spec.label in message else f"optimizer {name!r}: {message}") from None


def create(name: str, settings: Any, backend: Any, *, progress: bool = False, **options: Any) -> Any:
    """The stage optimizer of ``name`` with ``settings``, evaluating through ``backend``."""
    spec = get(name)
    if not isinstance(settings, spec.settings_type):
        raise ValueError(f"optimizer {name!r} takes {spec.settings_type.__name__}, got {type(settings).__name__}")
    return spec.factory(settings, backend, progress=progress, **options)


def name_of(settings: Any) -> str:
    """The registered optimizer whose settings type ``settings`` is (the inverse of :func:`get`)."""
    for n in names():
        if isinstance(settings, get(n).settings_type):
            return n
    raise ValueError(f"no registered optimizer takes {type(settings).__name__}")
