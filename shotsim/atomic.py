"""Atomic file writes, the one helper every writer of the project uses (stdlib `os` only).

A file is written under a temporary name in its own directory and renamed over the target with `os.replace`
only when the write succeeded, so a reader sees the old file or the new one, never half of one. Temporary
names start with TMP_MARK (hidden, and no `*.parquet`-style glob matches them): readers skip `is_temp` names.
"""
from __future__ import annotations

import contextlib
import itertools
import os

TMP_MARK = ".tmp-"
_serial = itertools.count()


def is_temp(name: str) -> bool:
    """True for a file name (no directory) that `atomic_path` made: a write in progress or left by a kill."""
    return os.path.basename(name).startswith(TMP_MARK)


@contextlib.contextmanager
def atomic_path(path, *, suffix: str = ".partial", makedirs: bool = False, fsync: bool = False):
    """Yield a fresh temporary path beside `path` (`.tmp-<pid>-<n>-<name><suffix>`, created empty, mode 0644
    less the umask); on normal exit rename it over `path`, on an exception remove it and re-raise.

    suffix: how the temporary name ends (writers that pick the format from the extension, say np.savez, need
    theirs). makedirs: create the parent directory first. fsync: flush the file to disk before the rename."""
    path = os.fspath(path)
    d, name = os.path.split(os.path.abspath(path))
    if makedirs:
        os.makedirs(d, exist_ok=True)
    while True:
        tmp = os.path.join(d, f"{TMP_MARK}{os.getpid()}-{next(_serial)}-{name}{suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            break
        except FileExistsError:
            continue
    try:
        yield tmp
        if fsync:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes(path, data: bytes, **kw) -> None:
    """Write `data` to `path` atomically (kw as atomic_path)."""
    with atomic_path(path, **kw) as tmp, open(tmp, "wb") as fh:
        fh.write(data)


def write_text(path, text: str, *, encoding: str = "utf-8", **kw) -> None:
    """Write `text` to `path` atomically, newlines as given (kw as atomic_path)."""
    write_bytes(path, text.encode(encoding), **kw)
