"""Record a reference gait from a NAO: NAOqi's own walk with the paper's parameters, or the robot
walked by hand, sampled from ALMemory at the motion cycle into a CSV that ``--reference`` reads.

The paper's reference is "joint angles recorded from NAO's angle sensors while walking"
with StepX 0.04 m, StepTheta 0.349 rad and a 3 s cycle (:mod:`nao_cpg_env.paper`). NAOqi's
``moveToward(x, y, theta, config)`` takes normalised velocities and the step limits in
``config``: ``x = 1`` with ``MaxStepX`` = the paper's StepX walks straight at that step;
the circular gait adds ``theta = -1`` (a right turn, as the paper's) with ``MaxStepTheta``
= its StepTheta. ``MaxStepFrequency = 0`` asks for NAOqi's slowest steps; the cycle NAOqi
really walks is measured from the log and written next to the CSV (``<stem>_params.json``,
``period``), where the reference loader reads it.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nao_cpg_env.controllers import CONTROL_PERIOD_V5
from nao_cpg_env.joints import LEG_JOINTS
from nao_cpg_env.jsonio import write_json
from nao_cpg_env.naoqi import keys
from nao_cpg_env.naoqi.session import Session, clock_of
from nao_cpg_env.paper import FORWARD_PER_CYCLE, GAIT_PERIOD, GAITS, YAW_PER_STEP
from nao_cpg_env.reference.loader import estimate_period

#: Walks ``record`` can start; ``none`` records while someone walks the robot.
WALKS: tuple[str, ...] = GAITS + ("none",)
#: Keys recorded every sample: the leg joint sensors, then the FSRs (kg).
RECORD_KEYS: tuple[str, ...] = keys.JOINT_SENSOR_KEYS + keys.FSR_KEYS
#: Seconds NAOqi's walk runs before recording starts (its start-up steps are left out).
WALK_LEAD_IN: float = 2.0


def move_config(walk: str) -> tuple[float, float, float, list[list[Any]]]:
    """``(x, y, theta, config)`` of ``ALMotion.moveToward`` for the paper's ``walk``."""
    if walk not in GAITS:
        raise ValueError(f"NAOqi's walk is started for one of {GAITS}, got {walk!r}")
    config = [["MaxStepX", FORWARD_PER_CYCLE], ["MaxStepTheta", YAW_PER_STEP], ["MaxStepFrequency", 0.0]]
    return 1.0, 0.0, (-1.0 if walk == "circular" else 0.0), config


@dataclass
class Recording:
    path: Path
    samples: int
    duration: float
    period: float
    missed: int


def record(session: Session, seconds: float, out: str | Path, walk: str = "straight",
           sample_period: float = CONTROL_PERIOD_V5) -> Recording:
    """Record ``seconds`` of the leg joint sensors and FSRs every ``sample_period`` into ``out`` (CSV).

    ``walk``: start NAOqi's walk with the paper's parameters (``straight``, ``circular``) or
    record as the robot is (``none``). The walk is stopped at the end, on Ctrl-C and on errors.
    """
    if walk not in WALKS:
        raise ValueError(f"walk must be one of {WALKS}, got {walk!r}")
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a positive number, got {seconds!r}")
    if not (np.isfinite(sample_period) and sample_period > 0):
        raise ValueError(f"sample_period must be a positive number of seconds, got {sample_period!r}")
    out = Path(out)
    if out.suffix.lower() != ".csv":
        raise ValueError(f"the recording is a CSV: give a path ending in .csv, got {out}")
    clock = clock_of(session)
    memory = session.service("ALMemory")
    motion = session.service("ALMotion") if walk != "none" else None
    rows: list[list[float]] = []
    missed = 0
    try:
        if motion is not None:
            motion.wakeUp()
            session.service("ALRobotPosture").goToPosture(keys.STAND_POSTURE, 0.5)
            motion.moveToward(*move_config(walk))
            clock.sleep_until(clock.now() + WALK_LEAD_IN)
        t0 = clock.now()
        n = int(round(seconds / sample_period))
        for k in range(n):
            due = t0 + k * sample_period
            clock.sleep_until(due)
            values = memory.getListData(list(RECORD_KEYS))
            now = clock.now()
            if now - due > sample_period:
                missed += 1
            rows.append([now - t0, *[np.nan if v is None else float(v) for v in values]])
    finally:
        if motion is not None:
            motion.stopMove()
    if len(rows) < 2:
        raise ValueError("fewer than two samples recorded")
    data = np.array(rows)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("time",) + RECORD_KEYS)
        for row in data:
            w.writerow([f"{row[0]:.4f}"] + [repr(float(v)) for v in row[1:]])
    hip = data[:, 1 + LEG_JOINTS.index("LHipPitch")]
    period = estimate_period(data[:, 0], hip, default=GAIT_PERIOD)
    side = {"source": "NAOqi ALMemory joint sensors", "walk": walk, "sample_period": sample_period,
            "period": period, "period_measured": bool(period != GAIT_PERIOD),
            "move_config": None if walk == "none" else move_config(walk)[3], "missed_samples": missed}
    write_json(out.with_name(out.stem + "_params.json"), side)
    return Recording(out, len(rows), float(data[-1, 0]), float(period), missed)
