"""Load reference joint trajectories (shipped gaits or a robot's log) from CSV.

Layout: a ``time`` column (seconds, strictly increasing) and one column per
NAOqi leg joint name, radians. Column names may also be NAOqi ALMemory keys such
as ``Device/SubDeviceList/LHipPitch/Position/Sensor/Value`` (an ``.../Actuator/Value``
column is used only where no sensor column exists). Other columns are ignored.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from ..paths import asset_path
from ..joints import CPG_JOINTS, LEG_JOINTS
from ..paper import GAIT_PERIOD, GAITS

_ALMEMORY = re.compile(r"^Device/SubDeviceList/(\w+)/Position/(Sensor|Actuator)/Value$")
_TIME_NAMES = ("time", "t", "time_s")


@dataclass(frozen=True)
class Reference:
    """Reference joint trajectories: ``time (T,)``, ``angles (T, J)`` in ``joint_names`` order, ``period`` (s).

    ``phase_zero_time``: a time at which the gait phase is 0 (phase 0 = start of the
    double support before the left swing, for the shipped gaits).
    """

    time: NDArray[np.float64]
    angles: NDArray[np.float64]
    joint_names: tuple[str, ...]
    period: float
    name: str = ""
    phase_zero_time: float = 0.0

    @property
    def dt(self) -> float:
        """Mean sampling interval (s)."""
        return float((self.time[-1] - self.time[0]) / max(self.time.size - 1, 1))

    @property
    def phase(self) -> NDArray[np.float64]:
        """Gait phase in [0, 1) at each sample."""
        return np.mod((self.time - self.phase_zero_time) / self.period, 1.0)

    def select(self, joint_names: Sequence[str]) -> NDArray[np.float64]:
        """Columns ``(T, k)`` of the named joints, in the order given."""
        missing = [j for j in joint_names if j not in self.joint_names]
        if missing:
            raise ValueError(f"reference {self.name!r} has no joint(s) {missing}; it has {list(self.joint_names)}")
        return self.angles[:, [self.joint_names.index(j) for j in joint_names]]

    def resample(self, dt: float) -> "Reference":
        """Linear interpolation onto ``time[0], time[0] + dt, ...`` up to the last sample."""
        span = float(self.time[-1] - self.time[0])
        if not (np.isfinite(dt) and 0 < dt <= span):
            raise ValueError(f"dt must be > 0 and at most the reference's span ({span:g} s), got {dt}")
        n = int(np.floor(span / dt + 1e-9)) + 1
        t = self.time[0] + dt * np.arange(n)
        a = np.column_stack([np.interp(t, self.time, self.angles[:, j]) for j in range(self.angles.shape[1])])
        return replace(self, time=t, angles=a)

    def window(self, start: float, stop: float) -> "Reference":
        """Samples with ``start <= time < stop``."""
        keep = (self.time >= start - 1e-9) & (self.time < stop - 1e-9)
        if not np.any(keep):
            raise ValueError(f"window [{start}, {stop}) holds no samples of reference {self.name!r} ({self.time[0]}..{self.time[-1]} s)")
        return replace(self, time=self.time[keep], angles=self.angles[keep])

    def periodic(self, duration: float, dt: float | None = None) -> "Reference":
        """The first cycle repeated to cover ``[time[0], time[0] + duration)`` (for exactly periodic references)."""
        dt = self.dt if dt is None else dt
        if not (np.isfinite(duration) and duration > 0 and np.isfinite(dt) and dt > 0):
            raise ValueError(f"duration and dt must be positive finite numbers, got {duration}, {dt}")
        n = int(round(duration / dt))
        t = self.time[0] + dt * np.arange(n)
        base = self.window(self.time[0], self.time[0] + self.period)
        # wrap the first cycle and interpolate periodically
        tc = np.concatenate([base.time, [base.time[0] + self.period]])
        ac = np.vstack([base.angles, base.angles[:1]])
        tm = self.time[0] + np.mod(t - self.time[0], self.period)
        a = np.column_stack([np.interp(tm, tc, ac[:, j]) for j in range(ac.shape[1])])
        return replace(self, time=t, angles=a)

    def cycle(self, index: int) -> NDArray[np.float64]:
        """Angles of gait cycle ``index`` (from ``time[0]``), ``(samples, J)``."""
        start = self.time[0] + index * self.period
        return self.window(start, start + self.period).angles


def _canonical(column: str) -> tuple[str, int] | None:
    """(joint name, priority) for a joint column (priority 0 sensor/plain, 1 actuator), else None."""
    name = column.strip()
    m = _ALMEMORY.match(name)
    if m:
        name, kind = m.group(1), m.group(2)
        return (name, 0 if kind == "Sensor" else 1) if name in LEG_JOINTS else None
    return (name, 0) if name in LEG_JOINTS else None


def reference_path(name_or_path: str | Path) -> Path:
    """The CSV of a shipped gait name (e.g. 'straight', 'circular_measured') or a path as given."""
    text = str(name_or_path)
    if not text.endswith(".csv") and "/" not in text and "\\" not in text:
        try:
            return asset_path("reference", f"{text}.csv")
        except FileNotFoundError:
            shipped = GAITS + tuple(f"{g}_measured" for g in GAITS)
            raise FileNotFoundError(f"unknown reference {text!r}: give one of {list(shipped)} or a path to a .csv file") from None
    path = Path(text)
    if not path.is_file():
        raise FileNotFoundError(f"reference file {path} not found")
    return path


def _sidecar(path: Path) -> dict:
    """The params JSON beside a CSV: ``<stem>_params.json``, or ``<gait>_params.json`` for ``<gait>_*.csv`` of a shipped gait."""
    candidates = [path.with_name(path.stem + "_params.json")]
    gait = path.stem.split("_")[0]
    if gait in GAITS:
        candidates.append(path.with_name(gait + "_params.json"))
    for candidate in candidates:
        if candidate.is_file():
            try:
                return json.loads(candidate.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"{candidate}: not valid JSON ({exc})") from None
    return {}


def estimate_period(time: NDArray[np.float64], signal: NDArray[np.float64], default: float = GAIT_PERIOD) -> float:
    """Period of a roughly periodic signal from its autocorrelation's first peak (``default`` if none)."""
    if time.size < 8:
        return default
    dt = float(np.mean(np.diff(time)))
    x = signal - signal.mean()
    ac = np.correlate(x, x, mode="full")[x.size - 1 :]
    if ac[0] <= 0:
        return default
    ac = ac / ac[0]
    neg = np.nonzero(ac < 0)[0]
    if neg.size == 0:
        return default
    lag = neg[0] + int(np.argmax(ac[neg[0] :]))
    return float(lag * dt) if ac[lag] > 0.3 else default


def load_reference(
    name_or_path: str | Path,
    dt: float | None = None,
    *,
    period: float | None = None,
    required: Sequence[str] = CPG_JOINTS,
) -> Reference:
    """Load a shipped gait ('straight', 'circular', or 'straight_measured'/'circular_measured') or a CSV file.

    ``dt``: resample to this step. ``period``: override (else from the params JSON beside
    the file, else estimated from LHipPitch). ``required``: joints that must be present.
    Raises ``FileNotFoundError`` / ``ValueError`` naming the file, column or row at fault.
    """
    path = reference_path(name_or_path)
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    time_col = next((i for i, h in enumerate(header) if h.lower() in _TIME_NAMES), None)
    if time_col is None:
        raise ValueError(f"{path}: no time column (one of {_TIME_NAMES}) in header {header}")
    chosen: dict[str, tuple[int, int]] = {}
    for i, h in enumerate(header):
        c = _canonical(h)
        if c and (c[0] not in chosen or c[1] < chosen[c[0]][1]):
            chosen[c[0]] = (i, c[1])
    missing = [j for j in required if j not in chosen]
    if missing:
        raise ValueError(f"{path}: missing joint column(s) {missing}")
    names = tuple(j for j in LEG_JOINTS if j in chosen)
    cols = [time_col] + [chosen[j][0] for j in names]
    body = [r for r in rows[1:] if any(cell.strip() for cell in r)]
    if len(body) < 2:
        raise ValueError(f"{path}: fewer than two data rows")
    data = np.empty((len(body), len(cols)))
    for r, row in enumerate(body):
        line = r + 2
        if len(row) < len(header):
            raise ValueError(f"{path}: row {line} has {len(row)} fields, header has {len(header)}")
        for k, c in enumerate(cols):
            try:
                data[r, k] = float(row[c])
            except ValueError:
                raise ValueError(f"{path}: row {line}, column {header[c]!r}: not a number ({row[c]!r})") from None
    bad = ~np.isfinite(data)
    if bad.any():
        r, k = map(int, np.argwhere(bad)[0])
        raise ValueError(f"{path}: row {r + 2}, column {header[cols[k]]!r}: NaN or infinite value")
    time, angles = data[:, 0], data[:, 1:]
    step = np.diff(time)
    if np.any(step <= 0):
        r = int(np.nonzero(step <= 0)[0][0])
        raise ValueError(f"{path}: time not strictly increasing at row {r + 3} ({time[r]} -> {time[r + 1]})")
    big = np.abs(angles) > 2 * np.pi
    if big.any():
        r, k = map(int, np.argwhere(big)[0])
        raise ValueError(f"{path}: row {r + 2}, column {header[cols[k + 1]]!r}: |angle| {angles[r, k]:g} > 2*pi; degrees instead of radians?")
    meta = _sidecar(path)
    if period is None:
        period = meta.get("period")
    if period is None:
        period = estimate_period(time, angles[:, names.index("LHipPitch")]) if "LHipPitch" in names else GAIT_PERIOD
    try:
        period_s = float(period)
    except (TypeError, ValueError):
        period_s = float("nan")
    if not (np.isfinite(period_s) and period_s > 0):
        raise ValueError(f"{path}: period must be a positive number (argument or 'period' in its params JSON), got {period!r}")
    period = period_s
    ref = Reference(time, angles, names, float(period), path.stem, float(meta.get("phase_zero_time", 0.0)))
    return ref.resample(dt) if dt is not None else ref
