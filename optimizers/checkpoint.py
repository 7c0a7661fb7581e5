"""Checkpoints as data, and stopping cleanly on SIGINT / SIGTERM.

A checkpoint is one ``.npz`` file (read with ``allow_pickle=False``, so loading it runs no code):
its arrays, plus ``meta``, the JSON of everything else (settings, counters, the run's generator
state as numpy's bit-generator state dict) with each array replaced by a reference, plus
``sha256``, the digest of the JSON and of every array's name, dtype, shape and bytes. On load the
format name, its version and the digest are checked: a truncated, damaged or foreign file is a
one-line ``ValueError`` naming the file.

An optimizer's state object goes into a checkpoint as data: its class is registered with
:func:`checkpoint_state` and provides ``to_data() -> dict`` and ``from_data(dict)``; only
registered classes are rebuilt on load.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import signal
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

CHECKPOINT_NAME = "checkpoint.npz"
CHECKPOINT_FORMAT = "nao-cpg-checkpoint"
CHECKPOINT_VERSION = 2

_STATE_TYPES: dict[str, type] = {}
_MARKERS = ("__array__", "__tuple__", "__state__")


def checkpoint_state(cls: type) -> type:
    """Class decorator: instances of ``cls`` may be stored in a checkpoint (through their
    ``to_data()`` / ``from_data()``), under the class name."""
    if not (callable(getattr(cls, "to_data", None)) and callable(getattr(cls, "from_data", None))):
        raise TypeError(f"{cls.__name__} needs to_data() and a from_data() classmethod to be checkpointed")
    _STATE_TYPES[cls.__name__] = cls
    return cls


class Interrupted(Exception):
    """Raised after a checkpoint when SIGINT or SIGTERM asked the run to stop (it pickles, so it
    can cross a process boundary)."""

    def __init__(self, signum: int):
        super().__init__(f"stopped by signal {signal.Signals(signum).name}; resume with --resume")
        self.signum = signum

    def __reduce__(self):
        return (type(self), (self.signum,))


def _encode(obj: Any, arrays: dict[str, np.ndarray]) -> Any:
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError("a checkpoint cannot hold an object array")
        key = f"a{len(arrays)}"
        arrays[key] = np.ascontiguousarray(obj)
        return {"__array__": key}
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str) or k in _MARKERS:
                raise TypeError(f"a checkpoint's mapping keys must be strings other than {_MARKERS}, got {k!r}")
            out[k] = _encode(v, arrays)
        return out
    if isinstance(obj, tuple):
        return {"__tuple__": [_encode(v, arrays) for v in obj]}
    if isinstance(obj, list):
        return [_encode(v, arrays) for v in obj]
    name = type(obj).__name__
    if _STATE_TYPES.get(name) is type(obj):
        return {"__state__": name, "data": _encode(obj.to_data(), arrays)}
    raise TypeError(f"a checkpoint cannot hold a {name} (register its class with checkpoint_state)")


def _decode(obj: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(obj, list):
        return [_decode(v, arrays) for v in obj]
    if isinstance(obj, dict):
        if "__array__" in obj:
            return arrays[obj["__array__"]]
        if "__tuple__" in obj:
            return tuple(_decode(v, arrays) for v in obj["__tuple__"])
        if "__state__" in obj:
            cls = _STATE_TYPES.get(obj["__state__"])
            if cls is None:
                raise ValueError(f"unknown state type {obj['__state__']!r}")
            return cls.from_data(_decode(obj["data"], arrays))
        return {k: _decode(v, arrays) for k, v in obj.items()}
    return obj


def _digest(meta: bytes, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256(meta)
    for key in sorted(arrays):
        a = arrays[key]
        h.update(f"{key}|{a.dtype.str}|{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def as_data(payload: Any) -> Any:
    """``payload`` as it comes back from a checkpoint (tuples kept, numpy scalars as Python
    numbers): for comparing a run's settings with a checkpoint's."""
    arrays: dict[str, np.ndarray] = {}
    return _decode(json.loads(json.dumps(_encode(payload, arrays))), arrays)


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Write ``payload`` (mappings, lists, tuples, numbers, strings, arrays and registered state
    objects) to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    body = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "payload": _encode(payload, arrays)}
    meta = json.dumps(body, sort_keys=True).encode()
    digest = _digest(meta, arrays)
    buffer = io.BytesIO()
    np.savez(buffer, meta=np.frombuffer(meta, dtype=np.uint8), sha256=np.frombuffer(digest.encode(), dtype=np.uint8),
             **arrays)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(buffer.getbuffer())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`; ``ValueError`` naming ``path`` when
    it is not an intact checkpoint of this format and version."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")

    def refuse(why: str) -> ValueError:
        return ValueError(f"{path} is not a usable checkpoint: {why}; start afresh without --resume")

    try:
        with np.load(path, allow_pickle=False) as z:
            entries = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError, RuntimeError) as exc:
        raise refuse(f"damaged, truncated or not a checkpoint ({type(exc).__name__}: {exc})") from None
    meta, digest = entries.pop("meta", None), entries.pop("sha256", None)
    if meta is None or digest is None or meta.dtype != np.uint8 or digest.dtype != np.uint8:
        raise refuse("no checkpoint header")
    meta_bytes = meta.tobytes()
    if _digest(meta_bytes, entries) != digest.tobytes().decode("ascii", "replace"):
        raise refuse("its SHA-256 does not match its content (damaged)")
    try:
        body = json.loads(meta_bytes)
    except ValueError:
        raise refuse("unreadable header") from None
    if not isinstance(body, dict) or body.get("format") != CHECKPOINT_FORMAT:
        raise refuse("not a nao-cpg checkpoint")
    if body.get("version") != CHECKPOINT_VERSION:
        raise refuse(f"format version {body.get('version')}, this version reads {CHECKPOINT_VERSION}")
    try:
        payload = _decode(body["payload"], entries)
    except (KeyError, TypeError, ValueError) as exc:
        raise refuse(f"inconsistent content ({exc})") from None
    return payload


class StopOnSignal:
    """Context manager: SIGINT/SIGTERM set ``requested`` instead of killing the process, so the
    run checkpoints at the end of the current generation and stops (:meth:`check` raises
    :class:`Interrupted`). A second signal while stopping falls back to the default handler.

    In a worker process of a coordinating parent (:func:`optimizers.jobs.run_jobs`),
    :attr:`external` is set: SIGINT (which the terminal sends to the whole process group) is left
    ignored, and the run stops when ``external()`` returns a signal number, i.e. when the parent
    asks, so every worker stops at its next step and the parent collects them."""

    #: Set in worker processes: returns the signal the parent stopped for, or None.
    external: Callable[[], int | None] | None = None

    def __init__(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)):
        self.signals = signals
        self.requested: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum, frame) -> None:
        if self.requested is not None:
            signal.signal(signum, self._previous.get(signum, signal.SIG_DFL))
            os.kill(os.getpid(), signum)
            return
        self.requested = signum

    def __enter__(self) -> "StopOnSignal":
        for s in self.signals:
            if s == signal.SIGINT and StopOnSignal.external is not None:
                continue  # the parent's business
            try:
                self._previous[s] = signal.signal(s, self._handle)
            except ValueError:  # not the main thread: signals cannot be caught here
                pass
        return self

    def __exit__(self, *exc) -> None:
        for s, prev in self._previous.items():
            signal.signal(s, prev)
        self._previous.clear()

    def check(self) -> None:
        if self.requested is None and StopOnSignal.external is not None:
            self.requested = StopOnSignal.external()
        if self.requested is not None:
            raise Interrupted(self.requested)
