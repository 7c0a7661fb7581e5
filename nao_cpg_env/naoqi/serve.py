"""Serve a :class:`~nao_cpg_env.naoqi.fake.FakeSession` over a real ``qi`` connection.

A NAOqi stand-in on the network: the fake's services registered on a standalone
``qi.Session``, its physics in real time. ``nao-cpg deploy --ip 127.0.0.1 --port PORT`` and
``nao-cpg record`` then talk to it through LibQi exactly as to a robot, so the real
transport (argument marshalling, signals, round-trip times) is exercised without one.
Needs the ``qi`` package::

    python -m nao_cpg_env.naoqi.serve --port 9559      # Ctrl-C to stop
"""

from __future__ import annotations

import argparse
import inspect
import sys
import time
from typing import Any

from nao_cpg_env.naoqi.fake import FakeSession, Faults


def _qi():
    try:
        import qi  # noqa: PLC0415
    except ImportError:
        raise RuntimeError("serving the fake NAOqi needs the 'qi' package: pip install 'nao-cpg[nao]'") from None
    return qi


def _service_object(fake: FakeSession, name: str) -> Any:
    """A plain object whose methods forward to the fake's recorded, fault-injecting proxy of ``name``."""
    qi = _qi()
    proxy = fake.service(name)
    impl = proxy._impl
    methods = {}
    for method, fn in inspect.getmembers(type(impl), inspect.isfunction):
        if method.startswith("_"):
            continue
        n_args = len(inspect.signature(fn).parameters) - 1
        args = ", ".join(f"a{i}" for i in range(n_args))
        namespace: dict[str, Any] = {"forward": getattr(proxy, method)}
        exec(f"def {method}(self{', ' if args else ''}{args}):\n    return forward({args})", namespace)  # noqa: S102
        methods[method] = namespace[method]
    if name == "ALMemory":
        def subscriber(self, event):  # a qi.Signal fed by the fake's own event signal
            holder = type("Subscriber", (), {})()
            holder.signal = qi.Signal()
            fake.service("ALMemory").subscriber(event).signal.connect(lambda value: holder.signal(value))
            return holder
        methods["subscriber"] = subscriber
    return type(name, (), methods)()


def serve(fake: FakeSession | None = None, url: str = "tcp://127.0.0.1:0"):
    """Register ``fake``'s services on a standalone ``qi.Session`` listening at ``url``; start its physics.

    Returns ``(server_session, fake, endpoint_url)``; keep the session referenced while serving.
    """
    qi = _qi()
    fake = FakeSession(realtime=True) if fake is None else fake
    if not fake.realtime:
        raise ValueError("a served fake must run in real time: FakeSession(realtime=True)")
    server = qi.Session()
    server.listenStandalone(url)
    for name in ("ALMotion", "ALRobotPosture", "ALMemory", "DCM", "ALAutonomousLife"):
        server.registerService(name, _service_object(fake, name))
    fake.start()
    endpoint = next((e for e in server.endpoints() if e.startswith("tcp://127.0.0.1")), server.endpoints()[0])
    return server, fake, endpoint


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="A fake NAOqi (MuJoCo NAO) served over qi")
    ap.add_argument("--port", type=int, default=9559)
    ap.add_argument("--push-at", type=float, default=None, help="fault: push the robot over at this time, s")
    args = ap.parse_args(argv)
    sys.setswitchinterval(0.0005)  # the physics thread must not hold the GIL for the 5 ms default while a call waits
    server, fake, endpoint = serve(FakeSession(Faults(push_at=args.push_at), realtime=True),
                                   f"tcp://127.0.0.1:{args.port}")
    print(f"fake NAOqi at {endpoint}; Ctrl-C to stop", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        fake.stop()
        server.close()


if __name__ == "__main__":  # pragma: no cover
    main()
