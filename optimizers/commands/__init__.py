"""The ``nao-cpg`` command: one entry point, a subcommand per user-facing job.

Each subcommand is a module of this package (found automatically) that defines

- ``NAME``: the subcommand (``"fit"``), and ``ORDER``: its place in ``--help`` (an int);
- ``HELP``: one line for ``nao-cpg --help``;
- ``configure(parser)``: adds its arguments to an ``argparse.ArgumentParser``;
- ``run(args) -> int``: does the job and returns the exit code.

Modules import only ``argparse`` (and light helpers) at import time and do the heavy imports
inside ``run``, so ``nao-cpg --help`` stays fast. A new command is one new module; modules
whose name starts with ``_`` are helpers, not commands.

Errors: a :class:`UserError`, ``ValueError``, ``FileNotFoundError`` or ``PermissionError``
that reaches :func:`main` is printed as one line (``nao-cpg CMD: error: ...``) and exits 2;
Ctrl-C exits 130 with the command's own message (commands that checkpoint print how to
resume). ``NAO_CPG_DEBUG=1`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import shlex
import sys
from types import ModuleType
from typing import Sequence


class UserError(Exception):
    """Bad input from the user: printed as one line, exit status 2, no traceback."""


def command_modules() -> list[ModuleType]:
    """Every subcommand module of this package, in ``ORDER``."""
    modules = [importlib.import_module(f"{__name__}.{info.name}")
               for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_")]
    return sorted(modules, key=lambda m: (m.ORDER, m.NAME))


def build_parser() -> argparse.ArgumentParser:
    """The ``nao-cpg`` parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="nao-cpg",
        description="Central-pattern-generator walking of the NAO humanoid in MuJoCo: "
                    "reproduce Zhang et al. (ROBIO 2013), fit, compare, walk and train.")
    from nao_cpg_env import __version__

    parser.add_argument("--version", action="version", version=f"nao-cpg {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in command_modules():
        doc = (module.__doc__ or module.HELP).strip()
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=doc,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        module.configure(cmd)
        cmd.set_defaults(_run=module.run, _module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nao-cpg`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.command_line = "nao-cpg " + " ".join(shlex.quote(a) for a in argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except (UserError, ValueError, FileNotFoundError, PermissionError, IsADirectoryError) as exc:
        if os.environ.get("NAO_CPG_DEBUG"):
            raise
        print(f"nao-cpg {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if os.environ.get("NAO_CPG_DEBUG"):
            raise
        hint = getattr(args._module, "resume_hint", None)
        how = hint(args) if hint else None
        print(f"\nnao-cpg {args.command}: interrupted" + (f"; resume with: {how}" if how else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
