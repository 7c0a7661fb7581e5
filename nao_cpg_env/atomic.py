"""Files written atomically: a reader (or a crash) sees the old file or the new one, never a part.

:func:`atomic_path` / :func:`atomic_write` write to a temporary file in the same folder, flush
it to disk and rename it over the target; a failed write (full disk, no permission) removes
the temporary file, leaves the previous file as it was and raises :class:`WriteError` saying so.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path
from typing import Iterator


class WriteError(ValueError):
    """A file could not be written; the message names it and says the previous one is intact."""


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _write_failed(path: Path, exc: OSError) -> "WriteError":
    why = "the disk is full" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else (exc.strerror or str(exc))
    kept = "the previous file is left unchanged" if path.exists() else "nothing was written"
    return WriteError(f"could not write {path}: {why}; {kept}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yields a temporary path beside ``path``; whatever the block writes there replaces ``path``
    (fsync, then rename) when the block ends without an error. On an error the temporary file
    is removed and ``path`` stays as it was; an ``OSError`` becomes a :class:`WriteError`."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _write_failed(path, exc) from None
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise _write_failed(path, exc) from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


def atomic_write(path: str | os.PathLike, data: bytes | str) -> None:
    """Write ``data`` (text is UTF-8) to ``path`` atomically, see :func:`atomic_path`."""
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(payload)
            fh.flush()
