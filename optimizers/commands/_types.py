"""Argument types for the ``nao-cpg`` commands: each is an ``argparse`` ``type=`` that rejects a
bad value at parse time with a one-line message naming it (NaN, infinity, out of range,
not a number), before any work starts.

    parser.add_argument("--period", type=finite_float(min=0.3, max=20.0))
    parser.add_argument("--evaluations", type=positive_int)
    parser.add_argument("--seeds", type=seed, nargs="+")
    parser.add_argument("--set", type=key_value, action="append")
"""

from __future__ import annotations

import argparse
import math
import re
from typing import Any, Callable

_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def _bound_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    return f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}{right}"


def finite_float(min: float | None = None, max: float | None = None, *, min_open: bool = False,
                 max_open: bool = False) -> Callable[[str], float]:
    """A float type: finite (no NaN, no infinity), within ``[min, max]`` (an end ``*_open``
    excludes it; None: unbounded)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        below = min is not None and (value <= min if min_open else value < min)
        above = max is not None and (value >= max if max_open else value > max)
        if below or above:
            raise argparse.ArgumentTypeError(f"{text} is outside {_bound_text(min, max, min_open, max_open)}")
        return value

    parse.__name__ = "number"  # argparse names the type in its messages
    return parse


def probability(text: str) -> float:
    """A float in [0, 1]."""
    return finite_float(0.0, 1.0)(text)


probability.__name__ = "probability"


def positive_float(text: str) -> float:
    """A finite float > 0."""
    return finite_float(0.0, min_open=True)(text)


positive_float.__name__ = "positive number"


def int_range(min: int | None = None, max: int | None = None) -> Callable[[str], int]:
    """An integer type within ``[min, max]`` (None: unbounded); ``"1e3"`` and ``"2.5"`` are refused."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if (min is not None and value < min) or (max is not None and value > max):
            if max is None:
                raise argparse.ArgumentTypeError(f"{text} must be >= {min}")
            if min is None:
                raise argparse.ArgumentTypeError(f"{text} must be <= {max}")
            raise argparse.ArgumentTypeError(f"{text} is outside [{min}, {max}]")
        return value

    parse.__name__ = "integer"
    return parse


def positive_int(text: str) -> int:
    """An integer >= 1 (budgets, counts, workers, cycles)."""
    return int_range(1)(text)


positive_int.__name__ = "positive integer"


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    return int_range(0)(text)


non_negative_int.__name__ = "non-negative integer"


def seed(text: str) -> int:
    """A random seed: an integer >= 0 (numpy's generators refuse negative seeds)."""
    try:
        return int_range(0)(text)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{exc}; seeds are integers >= 0") from None


seed.__name__ = "seed"


def scalar(text: str) -> Any:
    """A YAML scalar (``50`` -> int, ``0.1`` -> float, ``bipop`` -> str, ``null`` -> None,
    ``true`` -> bool); NaN and infinity are refused."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a scalar value") from None
    if isinstance(value, (list, dict)):
        raise argparse.ArgumentTypeError(f"{text!r}: give one value, not a list or mapping")
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    if isinstance(value, str) and value.strip().lower() in ("nan", "inf", "+inf", "-inf", "infinity", "-infinity"):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` (``KEY`` dotted names such as ``ga.population``) -> ``(KEY, scalar(VALUE))``."""
    key, eq, value = text.partition("=")
    key = key.strip()
    if not eq or not _KEY.match(key):
        raise argparse.ArgumentTypeError(f"{text!r}: expected KEY=VALUE, e.g. ga.population=50")
    if not value.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: no value after '='")
    try:
        return key, scalar(value)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{key}: {exc}") from None


key_value.__name__ = "KEY=VALUE"


def check_setting_types(overrides: dict[str, Any], settings_cls, label: str) -> None:
    """``ValueError`` naming the setting whose value has the wrong type for the dataclass
    ``settings_cls`` (e.g. ``ga.population=abc``) or is not finite."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(settings_cls)
    known = {f.name for f in dataclasses.fields(settings_cls)}
    for name, value in overrides.items():
        if name not in known:
            continue  # the settings class names unknown keys itself
        expected = hints.get(name)
        args = set(typing.get_args(expected)) or {expected}
        kinds = {a for a in args if a in (int, float, str, bool)}
        if value is None and type(None) in args:
            continue
        if isinstance(value, bool) and bool not in kinds:
            raise ValueError(f"{label} setting {name}={value!r}: expected {_type_names(kinds)}")
        if float in kinds and isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                raise ValueError(f"{label} setting {name}={value!r}: not a finite number")
            continue
        if int in kinds and isinstance(value, int):
            continue
        if str in kinds and isinstance(value, str):
            continue
        if bool in kinds and isinstance(value, bool):
            continue
        if kinds:
            raise ValueError(f"{label} setting {name}={value!r}: expected {_type_names(kinds)}")


def _type_names(kinds) -> str:
    order = [(int, "an integer"), (float, "a number"), (str, "a string"), (bool, "true/false")]
    return " or ".join(n for t, n in order if t in kinds) or "another type"
