"""One driver per run or sweep folder: a second train.py on the same OUT would redo (or, resuming a sweep,
delete as unfinished) the runs the first is still writing.

The lock is `fcntl.flock` on OUT/.lock, held while the driver trains. The kernel drops it when the
process ends however it ends (SIGKILL too), so a killed driver leaves no stale lock to clear by hand.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import time
from collections.abc import Iterator
from pathlib import Path

from experiment.inputs import UsageError

LOCK_FILE = ".lock"


@contextlib.contextmanager
def holding(folder: Path) -> Iterator[None]:
    """Hold `folder`'s lock (making the folder if need be), or raise UsageError naming the holder.

    Where the file system has no flock (some network mounts), the run goes on unlocked, as before locks.
    """
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        if _lock(fd, folder, tries=10):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def refuse_if_held(folder: Path) -> None:
    """Say "in use" before any other word about a folder a live driver holds (not "not empty", not "no
    save yet"): a look only, the driver itself takes the lock with `holding`."""
    try:
        fd = os.open(folder / LOCK_FILE, os.O_RDWR)
    except OSError:
        return  # no lock file: no driver has held it
    try:
        _lock(fd, folder, tries=1)
    finally:
        os.close(fd)


def refuse_if_held_above(folder: Path) -> None:
    """`refuse_if_held` for every folder above `folder`: a live sweep holds its OUT, not the run folders in
    it, and only its own workers may write there (a user's run there would be wiped or mixed)."""
    for parent in Path(folder).resolve().parents:
        try:  # only a folder of ours: a user's own `flock .lock` around train.py is not a driver
            ours = (parent / "sweep.json").is_file() or (parent / "run.json").is_file()
        except OSError:  # a folder we may not look into holds no driver of ours
            ours = False
        if ours:
            refuse_if_held(parent)


def _lock(fd: int, folder: Path, tries: int) -> bool:
    """True once locked, False where flock is not supported; UsageError if another process holds it.
    A driver tries for a second: another's `refuse_if_held` holds the lock for microseconds only."""
    for attempt in range(tries):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if attempt + 1 < tries:
                time.sleep(0.1)
        except OSError as e:
            if e.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                return False
            raise
    holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
    said = f"{folder} is in use by a live run or sweep (pid {holder})"
    raise UsageError(f"{said}: wait for it to end, or choose another --out")


def entries(folder: Path) -> list[Path]:
    """What a folder holds besides its lock file."""
    return [p for p in folder.iterdir() if p.name != LOCK_FILE] if folder.is_dir() else []
