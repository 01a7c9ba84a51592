"""The temporary folder a save writes beside its target, named for the process writing it.

A save killed mid-way (SIGKILL, the OOM killer, a power cut) leaves its temporary folder behind: a near
whole copy of the save, a replay buffer's worth for a deep agent. Nothing else ever deletes it, so a job
killed again and again fills the disk with hidden copies. The name says which process on which machine
wrote it, so the next save to the same path removes the ones whose process has ended, and never one that
a live process (this one included) is still writing. A folder of this process's own pid that it is not
writing is an earlier process's: a job restarted after a kill often gets the killed one's pid and host name
(a container restarted in place: the same hostname, the job pid 1 again).
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import uuid
from pathlib import Path


def _host() -> str:
    """This machine's name as a file name can hold it (a save folder may be on a disk others share)."""
    return re.sub(r"[^A-Za-z0-9.]", "_", socket.gethostname()) or "host"


_WRITING: set[str] = set()
"""The temporary folders this process is writing now (several threads may save at once)."""


def temp_folder(path: Path) -> Path:
    """Where a save to `path` is written before it is swapped into place; `release` it when done."""
    tmp = path.parent / f".{path.name}.tmp-{_host()}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    _WRITING.add(tmp.name)
    return tmp


def release(tmp: Path) -> None:
    """The save writing `tmp` is over (swapped into place, or failed and removed)."""
    _WRITING.discard(tmp.name)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # another user's process, or no pid we can ask about: leave its folder alone
    return True


def remove_abandoned(path: Path) -> None:
    """Delete the temporary folders of earlier saves to `path` whose process on this machine has ended (or,
    of this process's pid, that this process is not writing)."""
    prefix = f".{path.name}.tmp-{_host()}-"
    try:
        siblings = [p for p in path.parent.iterdir() if p.name.startswith(prefix)]
    except OSError:
        return
    for sibling in siblings:
        pid = sibling.name[len(prefix) :].partition("-")[0]
        if not pid.isdigit() or not sibling.is_dir() or sibling.is_symlink():
            continue
        ended = sibling.name not in _WRITING if int(pid) == os.getpid() else not _alive(int(pid))
        if ended:
            shutil.rmtree(sibling, ignore_errors=True)
