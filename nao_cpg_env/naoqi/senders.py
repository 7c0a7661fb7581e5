"""Two ways to send the leg commands: ALMotion (the default) or the DCM. Both take one filtered
12-vector per control tick (:data:`~nao_cpg_env.joints.LEG_JOINTS` order) and send the 11 leg
motors (:data:`~nao_cpg_env.naoqi.keys.COMMAND_JOINTS`; RHipYawPitch follows LHipYawPitch).

- :class:`ALMotionSender`: ``ALMotion.setAngles(joints, angles, speed_fraction)`` each tick.
  Non-blocking, supported on every NAOqi, leaves ALMotion's fall manager and its other
  protections in charge, and nothing fights it for the joints.
- :class:`DCMSender`: ``DCM.setAlias`` with one timed point per tick, ``lead`` seconds ahead
  of the DCM clock ("ClearAfter"): the DCM interpolates linearly between the timed points,
  exactly as the simulator between CPG samples, and network jitter up to ``lead`` costs no
  timing; but commands already queued keep running for ``lead`` after a stop, and ALMotion
  must be left idle (see docs/deploy.md).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.naoqi.keys import COMMAND_JOINTS, joint_actuator_key

_COLUMNS = [LEG_JOINTS.index(j) for j in COMMAND_JOINTS]

#: ALMotion's speed fraction for ``setAngles`` (the filter already limits the velocity).
SPEED_FRACTION: float = 1.0
#: How far ahead of the DCM clock the DCM sender schedules each command, seconds.
DCM_LEAD: float = 0.05
#: The DCM alias the sender creates.
DCM_ALIAS: str = "naoCpgLegs"


class Sender(Protocol):
    name: str

    def start(self) -> None: ...
    def send(self, command: ArrayLike) -> None: ...
    def stop(self, hold: ArrayLike) -> None: ...


def _motor_values(command: ArrayLike) -> list[float]:
    c = np.asarray(command, dtype=float).reshape(len(LEG_JOINTS))
    return [float(c[i]) for i in _COLUMNS]


def _is_qi(session: Any) -> bool:
    """Whether ``session`` is a LibQi session (whose calls take ``_async=True`` and return futures)."""
    return type(session).__module__.split(".")[0] == "qi"


class ALMotionSender:
    """``setAngles`` once per tick; over ``qi`` without waiting for the reply (a future), whose
    error, if any, is raised at the next tick (a lost connection shows one tick later)."""

    name = "almotion"

    def __init__(self, session: Any, speed_fraction: float = SPEED_FRACTION):
        if not 0 < speed_fraction <= 1:
            raise ValueError(f"speed_fraction must be in (0, 1], got {speed_fraction!r}")
        self.motion = session.service("ALMotion")
        self.speed_fraction = float(speed_fraction)
        self.asynchronous = _is_qi(session)
        self._pending: Any = None

    def start(self) -> None:
        self._pending = None

    def _check_pending(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None and pending.isFinished() and pending.hasError():
            raise RuntimeError(f"ALMotion.setAngles failed: {pending.error()}")

    def send(self, command: ArrayLike) -> None:
        args = (list(COMMAND_JOINTS), _motor_values(command), self.speed_fraction)
        if self.asynchronous:
            self._check_pending()
            self._pending = self.motion.setAngles(*args, _async=True)
        else:
            self.motion.setAngles(*args)

    def stop(self, hold: ArrayLike) -> None:
        self._pending = None
        self.motion.setAngles(list(COMMAND_JOINTS), _motor_values(hold), self.speed_fraction)


class DCMSender:
    name = "dcm"

    def __init__(self, session: Any, lead: float = DCM_LEAD):
        if not 0 < lead < 1:
            raise ValueError(f"DCM lead must be in (0, 1) s, got {lead!r}")
        self.dcm = session.service("DCM")
        self.lead_ms = int(round(1000 * lead))

    def start(self) -> None:
        self.dcm.createAlias([DCM_ALIAS, [joint_actuator_key(j) for j in COMMAND_JOINTS]])

    def _set(self, command: ArrayLike, update: str, delay_ms: int) -> None:
        when = self.dcm.getTime(delay_ms)
        self.dcm.setAlias([DCM_ALIAS, update, "time-separate", 0, [when], [[v] for v in _motor_values(command)]])

    def send(self, command: ArrayLike) -> None:
        self._set(command, "ClearAfter", self.lead_ms)

    def stop(self, hold: ArrayLike) -> None:
        """Drop every queued command: hold ``hold`` from now on."""
        self._set(hold, "ClearAll", 0)


SENDERS = {"almotion": ALMotionSender, "dcm": DCMSender}


def make_sender(name: str, session: Any) -> Sender:
    if name not in SENDERS:
        raise ValueError(f"unknown sender {name!r}; choose one of {sorted(SENDERS)}")
    return SENDERS[name](session)
