"""Whether the process that is writing a run folder still runs (its id, host and start time
are in the folder's ``meta.json``)."""

from __future__ import annotations

import os
import socket
from pathlib import Path

__all__ = ["process_start_time", "run_is_live"]


def process_start_time(pid: int) -> int | None:
    """The start time of process ``pid`` (clock ticks since boot, Linux), to tell it from a
    later process that reuses the id; None where /proc does not say."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return int(stat.rsplit(")", 1)[1].split()[19])
    except (OSError, ValueError, IndexError):
        return None


def run_is_live(meta: dict) -> bool | None:
    """Whether the process that wrote a ``running`` meta.json still runs: True or False on the
    host that ran it, None when it cannot be told (no pid recorded, or another host)."""
    pid, host = meta.get("pid"), meta.get("host")
    if not isinstance(pid, int) or host is None:
        return None
    if host != socket.gethostname():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # another user's process: it exists
    except OSError:
        return None
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        if state in ("Z", "X"):  # exited, not yet reaped
            return False
    except (OSError, IndexError):
        pass
    start = meta.get("pid_start")
    now = process_start_time(pid)
    if start is not None and now is not None and now != start:
        return False  # the id now belongs to another process
    return True
