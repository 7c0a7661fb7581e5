"""Load reference joint trajectories (shipped gaits or a robot's log) from CSV.

Layout: a ``time`` column (seconds, strictly increasing) and one column per
NAOqi leg joint name, radians. Column names may also be NAOqi ALMemory keys such
as ``Device/SubDeviceList/LHipPitch/Position/Sensor/Value`` (an ``.../Actuator/Value``
column is used only where no sensor column exists). Other columns are ignored.

Plausibility checks (each a ``ValueError`` naming the file, and the row, column or value):
a sample step or period that only makes sense in milliseconds, a period outside
:data:`PERIOD_RANGE`, an angle outside the joint's range in the NAO facts table widened by
:data:`JOINT_RANGE_MARGIN` (``allow_out_of_range=True`` accepts it). A UTF-8 byte-order mark
is accepted; a directory, a binary or an unreadable file is named as such.
"""

from __future__ import annotations

import csv
import io
import json
import re
from array import array
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from ..paths import asset_path
from ..joints import CPG_JOINTS, LEG_JOINTS
from ..nao_facts import joint_fact
from ..paper import GAIT_PERIOD, GAITS

#: Gait periods (s) a reference may have: from a fast trot of a small robot to a very slow walk.
PERIOD_RANGE: tuple[float, float] = (0.3, 20.0)
#: Largest median sample step (s) of a joint recording (4 Hz); a larger one is read as milliseconds.
MAX_SAMPLE_STEP: float = 0.25
#: How far (rad) an angle may lie outside the joint's range in the facts table (sensor noise, calibration).
JOINT_RANGE_MARGIN: float = 0.1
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
    """The CSV of a shipped gait name (e.g. 'straight', 'circular_measured') or a path as given;
    an existing path is always that file (never taken for a gait name)."""
    text = str(name_or_path)
    path = Path(text)
    if path.is_dir():
        raise IsADirectoryError(f"reference {path} is a directory, not a CSV file")
    if path.is_file():
        return path
    if not text.endswith(".csv") and "/" not in text and "\\" not in text:
        try:
            return asset_path("reference", f"{text}.csv")
        except FileNotFoundError:
            shipped = GAITS + tuple(f"{g}_measured" for g in GAITS)
            raise FileNotFoundError(f"unknown reference {text!r}: give one of {list(shipped)} or a path to a .csv file") from None
    raise FileNotFoundError(f"reference file {path} not found")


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
    # the autocorrelation through the FFT (zero-padded: linear, not circular): O(T log T)
    spec = np.fft.rfft(x, n=2 * x.size)
    ac = np.fft.irfft(np.abs(spec) ** 2, n=2 * x.size)[: x.size]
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
    allow_out_of_range: bool = False,
) -> Reference:
    """Load a shipped gait ('straight', 'circular', or 'straight_measured'/'circular_measured') or a CSV file.

    ``dt``: resample to this step. ``period``: override (else from the params JSON beside
    the file, else estimated from LHipPitch). ``required``: joints that must be present.
    ``allow_out_of_range``: accept angles outside the NAO joint ranges (see the module doc).
    Raises ``FileNotFoundError`` / ``ValueError`` naming the file, column or row at fault.
    """
    path = reference_path(name_or_path)
    header, names, cols, data = _read_columns(path, required)
    time, angles = data[:, 0], data[:, 1:]
    step = np.diff(time)
    if np.any(step <= 0):
        r = int(np.nonzero(step <= 0)[0][0])
        raise ValueError(f"{path}: time not strictly increasing at row {r + 3} ({time[r]} -> {time[r + 1]})")
    median_step = float(np.median(step))
    if median_step > MAX_SAMPLE_STEP:
        hint = " (milliseconds? the time column must be in seconds)" if median_step / 1000.0 <= MAX_SAMPLE_STEP else ""
        raise ValueError(f"{path}: median time step {median_step:g} s is not a joint recording's "
                         f"(at most {MAX_SAMPLE_STEP} s){hint}")
    big = np.abs(angles) > 2 * np.pi
    if big.any():
        r, k = map(int, np.argwhere(big)[0])
        raise ValueError(f"{path}: row {r + 2}, column {header[cols[k + 1]]!r}: |angle| {angles[r, k]:g} > 2*pi; degrees instead of radians?")
    if not allow_out_of_range:
        check_joint_ranges(path, names, angles)
    meta = _sidecar(path)
    if period is None:
        period = meta.get("period")
    source = str(path)
    if period is None:
        period = estimate_period(time, angles[:, names.index("LHipPitch")]) if "LHipPitch" in names else GAIT_PERIOD
        source += " (period estimated from LHipPitch; give it explicitly if wrong)"
    try:
        period_s = float(period)
    except (TypeError, ValueError):
        period_s = float("nan")
    if not (np.isfinite(period_s) and period_s > 0):
        raise ValueError(f"{path}: period must be a positive number (argument or 'period' in its params JSON), got {period!r}")
    period = check_period(period_s, source)
    ref = Reference(time, angles, names, float(period), path.stem, float(meta.get("phase_zero_time", 0.0)))
    return ref.resample(dt) if dt is not None else ref


def check_period(period: float, source: str) -> float:
    """``period`` (s) if it lies in :data:`PERIOD_RANGE`, else a ``ValueError`` naming ``source``."""
    lo, hi = PERIOD_RANGE
    period = float(period)
    if not (np.isfinite(period) and lo <= period <= hi):
        hint = "; milliseconds? periods are in seconds" if np.isfinite(period) and lo <= period / 1000.0 <= hi else ""
        raise ValueError(f"{source}: period {period:g} s outside the plausible range {lo:g}-{hi:g} s{hint}")
    return period


def check_joint_ranges(path: Path | str, names: Sequence[str], angles: NDArray[np.float64],
                       margin: float = JOINT_RANGE_MARGIN) -> None:
    """``ValueError`` naming the joint, row and value of the first angle outside the joint's
    range in the NAO facts table (``assets/nao``) widened by ``margin`` rad."""
    for k, name in enumerate(names):
        fact = joint_fact(name)
        lo, hi = float(fact["lower"]) - margin, float(fact["upper"]) + margin
        bad = np.flatnonzero((angles[:, k] < lo) | (angles[:, k] > hi))
        if bad.size:
            r = int(bad[0])
            value = float(angles[r, k])
            hint = "; degrees instead of radians?" if lo <= np.deg2rad(value) <= hi and abs(value) > np.pi else ""
            raise ValueError(f"{path}: row {r + 2}, joint {name}: angle {value:g} rad outside its range "
                             f"[{fact['lower']:g}, {fact['upper']:g}] rad (+-{margin:g} margin){hint}; "
                             "allow_out_of_range (--allow-out-of-range) accepts it")


def _read_columns(path: Path, required: Sequence[str]):
    """(header, joint names, column indices (time first), data (T, 1 + joints)) of a CSV: a
    well-formed file through ``np.loadtxt``, anything else row by row so that the error names
    the row and column (memory: the file's text and 8 bytes per value)."""
    try:
        raw = path.read_bytes()
    except IsADirectoryError:
        raise IsADirectoryError(f"reference {path} is a directory, not a CSV file") from None
    except PermissionError:
        raise PermissionError(f"reference {path} cannot be read (permission denied)") from None
    except OSError as exc:
        raise ValueError(f"reference {path} cannot be read: {exc.strerror or exc}") from None
    nul = raw.find(b"\x00", 0, 65536)
    if nul >= 0:
        raise ValueError(f"{path}: a binary file, not a CSV text file (NUL byte at offset {nul})")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text CSV file (undecodable byte at offset {exc.start}); "
                         "a binary file?") from None
    del raw
    reader = csv.reader(io.StringIO(text, newline=""))
    header, names, cols = _columns(path, reader, required)
    try:  # fast path: a well-formed numeric CSV
        data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2, comments=None)
        if data.shape[1] != len(header) or data.shape[0] < 2 or not np.isfinite(data[:, cols]).all():
            raise ValueError
        return header, names, cols, np.ascontiguousarray(data[:, cols])
    except ValueError:  # anything unusual: row by row, naming what is wrong
        return header, names, cols, _parse_rows(path, reader, header, cols)


def _columns(path: Path, reader, required: Sequence[str]):
    """(header, joint names, column indices (time first)) from the CSV's first row."""
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ValueError(f"{path}: empty file") from None
    except csv.Error as exc:
        raise ValueError(f"{path}: not a readable CSV file ({exc})") from None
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
    return header, names, [time_col] + [chosen[j][0] for j in names]


def _parse_rows(path: Path, reader, header: list[str], cols: list[int]) -> NDArray[np.float64]:
    """The data rows' ``cols`` (T, len(cols)), row by row, with errors naming row and column."""
    values = array("d")
    rows = 0
    line = 1
    try:
        for line, row in enumerate(reader, start=2):
            if not any(cell.strip() for cell in row):
                continue
            if len(row) < len(header):
                raise ValueError(f"{path}: row {line} has {len(row)} fields, header has {len(header)}")
            for c in cols:
                try:
                    values.append(float(row[c]))
                except ValueError:
                    raise ValueError(f"{path}: row {line}, column {header[c]!r}: not a number ({row[c]!r})") from None
            rows += 1
    except csv.Error as exc:
        raise ValueError(f"{path}: row {line + 1}: not a readable CSV line ({exc})") from None
    if rows < 2:
        raise ValueError(f"{path}: fewer than two data rows")
    data = np.frombuffer(values, dtype=float).reshape(rows, len(cols)).copy()
    bad = ~np.isfinite(data)
    if bad.any():
        r, k = map(int, np.argwhere(bad)[0])
        raise ValueError(f"{path}: row {r + 2}, column {header[cols[k]]!r}: NaN or infinite value")
    return data
