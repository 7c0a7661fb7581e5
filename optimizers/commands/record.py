"""Record a reference gait from a NAO: NAOqi's own walk with the paper's parameters
(StepX 0.04 m, StepTheta 0.349 rad, slowest steps) or, with ``--walk none``, while you walk
the robot. The leg joint sensors and FSRs are read from ALMemory every control cycle into a
CSV that ``--reference`` takes directly; the measured gait cycle goes to ``<stem>_params.json``
beside it. Needs the ``qi`` package (pip install "nao-cpg[nao]"). See docs/deploy.md.
"""

from __future__ import annotations

import argparse

from optimizers.commands import UserError
from optimizers.commands._types import int_range, positive_float

NAME = "record"
ORDER = 81
HELP = "record a reference gait (joint sensors, FSRs) from a real NAO into a CSV"


def configure(parser: argparse.ArgumentParser) -> None:
    from nao_cpg_env.paper import GAITS

    parser.add_argument("--ip", required=True, help="the robot's address")
    parser.add_argument("--port", type=int_range(1, 65535), default=9559, help="NAOqi port (default 9559)")
    parser.add_argument("--seconds", type=positive_float, default=30.0, help="seconds to record (default 30)")
    parser.add_argument("--out", required=True, help="CSV to write (e.g. walk.csv)")
    parser.add_argument("--walk", choices=GAITS + ("none",), default="straight",
                        help="start NAOqi's walk with the paper's parameters, or 'none' to record as you walk it")
    parser.add_argument("--robot", choices=("v5", "v6"), default="v5", help="sample period 10 ms (v5) or 12 ms (v6)")


def _connect(ip: str, port: int):
    """A NAOqi session; an unreachable robot or a missing ``qi`` is a one-line error."""
    from nao_cpg_env.naoqi.session import connect

    try:
        return connect(ip, port)
    except (RuntimeError, ConnectionError) as exc:
        raise UserError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from nao_cpg_env.controllers import CONTROL_PERIOD_V5, CONTROL_PERIOD_V6
    from nao_cpg_env.naoqi.record import record

    session = _connect(args.ip, args.port)
    rec = record(session, args.seconds, args.out, args.walk,
                 CONTROL_PERIOD_V6 if args.robot == "v6" else CONTROL_PERIOD_V5)
    print(f"recorded {rec.samples} samples over {rec.duration:.1f} s into {rec.path} "
          f"(gait cycle {rec.period:.2f} s, {rec.missed} late samples); use it with --reference {rec.path}")
    return 0
