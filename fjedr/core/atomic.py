"""Atomic file output: write to a temporary name in the same folder, then rename.

A reader (or a run interrupted by SIGINT, a full disk, a crash) sees either the
previous complete file or the new complete file, never a truncated one:
``os.replace`` within one folder is atomic on POSIX and Windows.  The temporary
file is removed if writing fails.

Also here: :func:`strict_json`, JSON that every parser accepts (non-finite numbers
become ``null``; Python's default writes ``Infinity``/``NaN``, which is not JSON).
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

__all__ = ["atomic_open", "atomic_group", "write_text", "write_bytes", "write_json", "strict_json"]


@contextlib.contextmanager
def atomic_group() -> Iterator[list]:
    """Files that are replaced together: the old set or the new set, also under SIGINT.

    Pass the yielded list as ``group`` to :func:`atomic_open` (or :func:`write_json`,
    :func:`write_text`) inside the block: each file is written to its temporary name;
    when the block ends normally, every temporary file is renamed to its path with
    SIGINT and SIGTERM held back (a signal that arrives meanwhile is delivered after
    the last rename).  On an exception no path is touched and the temporary files are
    deleted.
    """
    group: list[tuple[str, Path]] = []
    try:
        yield group
        held = _hold_signals()
        try:
            for tmp, path in group:
                os.replace(tmp, path)
        finally:
            _release_signals(held)
    except BaseException:
        for tmp, _ in group:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise


def _hold_signals():
    """Hold SIGINT and SIGTERM back: record them instead of acting (main thread only; else None).

    A Python-level handler, not a thread signal mask: a process-directed signal is delivered to any
    thread that does not block it (a host with threads, a dask client, a test worker), and Python
    then raises KeyboardInterrupt in the main thread at once, whatever the main thread's mask.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    caught: list[int] = []
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if handler is None:              # installed outside Python: cannot be put back, left alone
            continue
        previous[sig] = handler
        signal.signal(sig, lambda signum, frame: caught.append(signum))
    return previous, caught


def _release_signals(held) -> None:
    """Restore the handlers; a signal that arrived meanwhile is acted on now, as it would have been."""
    import os
    import signal

    if held is None:
        return
    previous, caught = held
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    for sig in dict.fromkeys(caught):
        handler = previous[sig]
        if callable(handler):
            handler(sig, None)           # e.g. signal.default_int_handler: KeyboardInterrupt here
        elif handler == signal.SIG_DFL:
            os.kill(os.getpid(), sig)    # the default action (SIGTERM: the process ends)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", group: list | None = None, **kwargs) -> Iterator[Any]:
    """Open a temporary file next to ``path`` for writing; on success rename it to ``path``.

    ``mode`` is ``"w"`` (text; ``kwargs`` go to :func:`open`, e.g. ``newline=""``) or
    ``"wb"``.  On an exception (KeyboardInterrupt included) ``path`` is untouched and
    the temporary file is deleted.  With ``group`` (from :func:`atomic_group`) the
    rename waits for the end of the group's block.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode = {mode!r}: must be 'w' or 'wb'")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" and "encoding" not in kwargs else {}),
                       **kwargs) as fh:
            yield fh
        os.chmod(tmp, 0o644)
        if group is not None:
            group.append((tmp, path))
        else:
            os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text(path: str | Path, text: str, group: list | None = None) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (with ``group``: when the group is replaced)."""
    with atomic_open(path, "w", group) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def _finite(obj: Any, where: str, bad: list[str]) -> Any:
    if isinstance(obj, dict):
        return {str(k): _finite(v, f"{where}.{k}" if where else str(k), bad) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v, f"{where}[{i}]", bad) for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist(), where, bad)
    if isinstance(obj, (float, np.floating)):
        if not math.isfinite(obj):
            bad.append(where)
            return None
        return float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def strict_json(obj: Any) -> tuple[Any, list[str]]:
    """``obj`` with every non-finite float replaced by None, and the paths of those values.

    Paths are written ``key.sub[0]``; numpy scalars and arrays become Python values, keys strings.
    """
    bad: list[str] = []
    return _finite(obj, "", bad), bad


def write_json(path: str | Path, obj: Any, group: list | None = None) -> Path:
    """Write ``obj`` as strict JSON (indent 2, newline at the end) atomically.

    Non-finite numbers must have been replaced first (:func:`strict_json`): a NaN or
    inf left in ``obj`` raises ``ValueError`` rather than writing invalid JSON.
    """
    return write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n", group)
