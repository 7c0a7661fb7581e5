"""Run a CPG genome (open loop) or a feedback controller on a NAO through NAOqi, after the sim-first check.

The command stream (the CPG online at the control period, the target rule, joint-range
clipping and velocity limits) is simulated in MuJoCo first and refused if the robot falls
or a motor sits at its torque limit too long; a feedback controller is stepped inside that
simulation on the model's sensors (its commands depend on them). ``--dry-run`` stops there: it prints the
verdict and writes the stream. Otherwise the robot goes to StandInit (stiffness ramp),
blends into the CPG and walks; a fall, Ctrl-C, a lost connection or a missed deadline
stops the CPG, sends it to Crouch and lowers its stiffness. Needs the ``qi`` package for a
real robot (pip install "nao-cpg[nao]"). Step by step: docs/deploy.md.
"""

from __future__ import annotations

import argparse

from optimizers.commands import UserError
from optimizers.commands._types import finite_float, int_range, positive_float, positive_int, probability

NAME = "deploy"
ORDER = 80
HELP = "run a genome or a feedback controller on a real NAO through NAOqi (sim-first check; --dry-run: check only)"


def configure(parser: argparse.ArgumentParser) -> None:
    from nao_cpg_env.paper import GAITS

    parser.add_argument("--genome", "--controller", dest="genome", required=True, metavar="FILE",
                        help="genome JSON (the open-loop CPG, e.g. assets/genomes/straight.json) or a controller "
                             "file (a genome with feedback gains, e.g. assets/genomes/straight_steer.json: it "
                             "reads the robot's FSRs and inertial unit every control period)")
    parser.add_argument("--gait", choices=GAITS, default=None,
                        help="gait of the genome (default: the file's; a mismatch is an error)")
    parser.add_argument("--ip", default=None, help="the robot's address (not needed with --dry-run)")
    parser.add_argument("--port", type=int_range(1, 65535), default=9559, help="NAOqi port (default 9559)")
    parser.add_argument("--dry-run", action="store_true", help="sim-first check and command stream only, no robot")
    parser.add_argument("--fake", action="store_true",
                        help="rehearse the whole run on the fake NAOqi session (the MuJoCo model behind NAOqi's names)")
    parser.add_argument("--robot", choices=("v5", "v6"), default="v5",
                        help="control period: 10 ms (v5) or 12 ms (v6); --control-period overrides")
    parser.add_argument("--control-period", type=positive_float, default=None, help="control period, s")
    parser.add_argument("--cycles", type=positive_int, default=None, help="gait cycles to walk (default 4)")
    parser.add_argument("--sender", choices=("almotion", "dcm"), default="almotion",
                        help="ALMotion.setAngles (default) or timed DCM commands")
    parser.add_argument("--margin", type=finite_float(0.0), default=None, help="margin kept from each joint-range end, rad (default 0.05)")
    parser.add_argument("--velocity-fraction", type=finite_float(0.0, 1.0, min_open=True), default=None,
                        help="fraction of the joint velocity limits commands may use (default 0.5)")
    parser.add_argument("--max-torso-angle", type=positive_float, default=None, help="torso AngleX/AngleY that stops the run, rad (default 0.5)")
    parser.add_argument("--max-late-periods", type=positive_float, default=None,
                        help="a command sent more than this many periods after its period ended stops the run (default 2)")
    parser.add_argument("--max-saturated-fraction", type=probability, default=None,
                        help="sim first: largest fraction of the walk with a motor at its torque limit (default 0.2)")
    parser.add_argument("--max-saturated-run", type=positive_float, default=None,
                        help="sim first: longest time one motor may stay at its torque limit, s (default 0.5)")
    parser.add_argument("--out", default="results/deploy", help="folder for the command stream, verdict and log")


def _config(args: argparse.Namespace, gait: str, feedback: dict | None = None):
    from nao_cpg_env.controllers import CONTROL_PERIOD_V5, CONTROL_PERIOD_V6
    from nao_cpg_env.naoqi.deploy import DeployConfig

    period = args.control_period or (CONTROL_PERIOD_V6 if args.robot == "v6" else CONTROL_PERIOD_V5)
    given = {"n_cycles": args.cycles, "range_margin": args.margin, "velocity_fraction": args.velocity_fraction,
             "max_torso_angle": args.max_torso_angle, "max_late_periods": args.max_late_periods,
             "max_saturated_fraction": args.max_saturated_fraction,
             "max_saturated_run": args.max_saturated_run}
    return DeployConfig(gait=gait, control_period=period, sender=args.sender,
                        **{k: v for k, v in given.items() if v is not None}, **(feedback or {}))


def _connect(ip: str, port: int):
    """A NAOqi session; an unreachable robot or a missing ``qi`` is a one-line error."""
    from nao_cpg_env.naoqi.session import connect

    try:
        return connect(ip, port)
    except (RuntimeError, ConnectionError) as exc:
        raise UserError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from nao_cpg_env.jsonio import write_json

    if not args.dry_run and not args.fake and not args.ip:
        raise UserError("give the robot's address with --ip, or --dry-run to check without a robot")
    from nao_cpg_env.controller_file import read_controller
    from nao_cpg_env.naoqi.deploy import check_controller, deploy

    spec = read_controller(args.genome, args.gait)  # a genome file is the open loop; errors name the file
    genome = spec.genome
    config = _config(args, spec.gait, {"feedback_kinds": spec.kinds, "feedback_gains": tuple(spec.gains)})
    out = Path(args.out)
    stem = Path(args.genome).stem
    stream, verdict = check_controller(genome, config)
    stream_path = stream.write_csv(out / f"{stem}_commands.csv")
    write_json(out / f"{stem}_sim_first.json", verdict.as_dict())
    print(verdict.summary())
    what = (f"closed loop on the model's sensors ({', '.join(spec.kinds)}): the robot's will differ with its own; "
            if spec.closed_loop else "")
    print(f"command stream: {stream_path} ({stream.commands.shape[0]} commands every "
          f"{1000 * config.control_period:g} ms; {what}{stream.clipped} clipped to the joint ranges, "
          f"{stream.rate_limited} rate-limited)")
    if args.dry_run or not verdict.accepted:
        return 0 if verdict.accepted else 1
    if args.fake:
        from nao_cpg_env.naoqi.fake import FakeSession

        session = FakeSession()
        reconnect = session.reconnect
    else:
        session = _connect(args.ip, args.port)
        reconnect = lambda: _connect(args.ip, args.port)  # noqa: E731
    report = deploy(session, genome, config, log_path=out / f"{stem}_log.csv", reconnect=reconnect, verdict=verdict)
    print(f"stopped: {report.stop_reason} ({report.detail}) after {report.ticks_sent} commands; "
          f"then {', '.join(report.stop_actions)}; log: {report.log}")
    if args.fake:
        x, y = session.data.qpos[0:2]
        print(f"the fake robot's torso moved {x:+.3f} m forward, {y:+.3f} m left; "
              f"{'it fell' if session.fallen else 'no fall'}")
    return 0 if report.stop_reason == "completed" else 1
