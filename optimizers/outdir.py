"""Output folders that do not lose results: one run per folder, no silent overwrite, atomic files.

- :class:`RunLock`: a run holds ``DIR/.lock`` (pid, host, start time) while it writes there; a
  second run into the same folder refuses with one line naming the holder. A lock left by a
  process that no longer exists on this host is stale and taken over.
- :func:`check_fresh`: a folder that already holds a result or a checkpoint is not written
  into unless the run resumes it (``--resume``) or replaces it (``--overwrite``).
- every result file is written through :func:`nao_cpg_env.atomic.atomic_write` (temporary
  file, fsync, rename): a reader sees the old file or the new one, and a failed write leaves
  the previous file as it was and says so.

See ``docs/hardening.md``.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from pathlib import Path
from typing import Iterable

from nao_cpg_env.atomic import WriteError, atomic_path, atomic_write  # noqa: F401  (re-exported)

LOCK_NAME = ".lock"
#: Files whose presence means the folder holds a run (finished or in progress).
RUN_FILES: tuple[str, ...] = ("result.json", "checkpoint.pkl", "checkpoint.npz", "walk_checkpoint.pkl",
                              "summary.json", "sweep.json")


class OutputError(ValueError):
    """An output folder cannot be used (busy, holds another run, not writable); one line,
    naming the folder."""


class OutputBusy(OutputError):
    """Another live run holds the folder's lock."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


class RunLock:
    """Context manager holding ``DIR/.lock`` for one run (re-entrant within one process).

    The lock file is created with ``O_EXCL``, so of two runs starting at once exactly one gets
    it. A lock whose pid is dead on this host is stale: it is removed and taken. A lock from
    another host cannot be checked and is honoured (remove it by hand if that run is gone)."""

    _held: dict[Path, int] = {}

    def __init__(self, out_dir: str | os.PathLike):
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / LOCK_NAME
        self._acquired = False

    def holder(self) -> dict | None:
        """The lock file's content (pid, host, started), or None when there is no lock."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None
        except OSError:
            return {}
        try:
            data = json.loads(text)
        except json.JSONDecodeError:
            return {}
        return data if isinstance(data, dict) else {}

    def _stale(self, info: dict) -> bool:
        if not info:  # empty or damaged: a writer that died between create and write
            try:
                return time.time() - self.path.stat().st_mtime > 10.0
            except FileNotFoundError:
                return True
        return info.get("host") == socket.gethostname() and isinstance(info.get("pid"), int) \
            and not _pid_alive(info["pid"])

    def acquire(self) -> "RunLock":
        key = Path(os.path.abspath(self.path))
        if RunLock._held.get(key, 0):
            RunLock._held[key] += 1
            self._key, self._acquired = key, True
            return self
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the output folder {self.out_dir}: {exc.strerror or exc}") from None
        record = json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                             "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}).encode()
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                info = self.holder()
                wait_until = time.monotonic() + 1.0
                while info == {} and time.monotonic() < wait_until:  # created, its record not written yet
                    time.sleep(0.01)
                    info = self.holder()
                if info is None:
                    continue  # released meanwhile
                if self._stale(info):
                    with contextlib.suppress(FileNotFoundError):
                        self.path.unlink()
                    continue
                who = f"pid {info.get('pid')} on {info.get('host')}" if info else "another run"
                raise OutputBusy(f"{self.out_dir} is in use by {who} (since {info.get('started', '?')}); "
                                 f"wait for it, choose another --out, or remove {self.path} if that run is gone") from None
            except OSError as exc:
                raise OutputError(f"cannot write to the output folder {self.out_dir}: {exc.strerror or exc}") from None
            try:
                os.write(fd, record)
            finally:
                os.close(fd)
            RunLock._held[key] = 1
            self._key, self._acquired = key, True
            return self
        raise OutputBusy(f"{self.out_dir}: could not take the lock {self.path}")

    def release(self) -> None:
        if not self._acquired:
            return
        self._acquired = False
        RunLock._held[self._key] -= 1
        if RunLock._held[self._key] == 0:
            del RunLock._held[self._key]
            info = self.holder()
            if info and info.get("pid") == os.getpid():
                with contextlib.suppress(FileNotFoundError):
                    self.path.unlink()

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def existing_run_files(out_dir: str | os.PathLike, names: Iterable[str] = RUN_FILES) -> list[str]:
    out_dir = Path(out_dir)
    return [n for n in names if (out_dir / n).exists()]


def check_fresh(out_dir: str | os.PathLike, *, resume: bool = False, overwrite: bool = False,
                names: Iterable[str] = RUN_FILES) -> None:
    """Refuse (``OutputError``) to start a new run in a folder that holds a result or a
    checkpoint, unless ``resume`` (continue it) or ``overwrite`` (replace it)."""
    if resume or overwrite:
        return
    found = existing_run_files(out_dir, names)
    if found:
        raise OutputError(f"{out_dir} already holds a run ({', '.join(found)}): add --resume to continue it, "
                          "--overwrite to replace it, or choose another --out")
