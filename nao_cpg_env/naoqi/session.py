"""Talking to NAOqi: connecting (the ``qi`` package, optional), reading the sensors, a wall clock.

Everything here takes a *session*: any object with ``service(name)`` returning the NAOqi
service proxy, as ``qi.Session`` does; :class:`nao_cpg_env.naoqi.fake.FakeSession` is one
for the tests. A session may carry its own ``clock`` (the fake's simulated time); otherwise
:class:`WallClock` is used.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import numpy as np

from nao_cpg_env.controllers import Sensors
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.naoqi.keys import DEFAULT_PORT, GRAVITY, SENSOR_KEYS
from nao_cpg_env.robot import FSR_NAMES


class Session(Protocol):
    def service(self, name: str) -> Any: ...


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, t: float) -> None: ...


class WallClock:
    """``time.monotonic`` seconds; :meth:`sleep_until` sleeps (never backwards)."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def clock_of(session: Session) -> Clock:
    """The session's own clock if it has one (a simulated robot), else the wall clock."""
    clock = getattr(session, "clock", None)
    return clock if clock is not None else WallClock()


def connect(ip: str, port: int = DEFAULT_PORT) -> Session:
    """A connected ``qi.Session`` to the robot at ``ip:port``.

    Needs the ``qi`` package (``pip install "nao-cpg[nao]"``, NAOqi 2.5 and later); a clear
    error otherwise, or when the robot cannot be reached.
    """
    try:
        import qi  # noqa: PLC0415
    except ImportError:
        raise RuntimeError("talking to a NAO needs the 'qi' package: pip install 'nao-cpg[nao]' "
                           "(NAOqi 2.5+; see docs/deploy.md for NAOqi 2.1 robots)") from None
    session = qi.Session()
    url = f"tcp://{ip}:{int(port)}"
    try:
        session.connect(url)
    except RuntimeError as exc:
        raise ConnectionError(f"cannot connect to NAOqi at {url}: {exc}") from None
    return session


def read_sensors(memory: Any, time_s: float = 0.0) -> Sensors:
    """One :class:`~nao_cpg_env.controllers.Sensors` sample from ALMemory (one ``getListData`` call).

    FSR loads are converted from NAOqi's kilograms to newtons.
    """
    values = memory.getListData(list(SENSOR_KEYS))
    if values is None or len(values) != len(SENSOR_KEYS):
        raise RuntimeError(f"ALMemory returned {0 if values is None else len(values)} values for {len(SENSOR_KEYS)} keys")
    v = np.array([np.nan if x is None else float(x) for x in values])
    n_j, n_f = len(LEG_JOINTS), len(FSR_NAMES)
    return Sensors(joint_angles=v[:n_j], fsr=v[n_j:n_j + n_f] * GRAVITY, gyro=v[n_j + n_f:n_j + n_f + 3],
                   torso_angles=v[n_j + n_f + 3:], time=float(time_s))

