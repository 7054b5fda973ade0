"""Process helpers of the kill tests."""

from __future__ import annotations

import pathlib
import time


def session_processes(sid: int) -> list[str]:
    """Command lines of the live processes of session ``sid`` (a killed process's leftovers)."""
    out = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmd = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":  # fields[3]: session id; Z: zombie
            out.append(cmd)
    return out


def wait_until_gone(sid: int, timeout: float = 10.0) -> list[str]:
    """The processes of session ``sid`` still alive after up to ``timeout`` seconds."""
    deadline = time.time() + timeout
    while (left := session_processes(sid)) and time.time() < deadline:
        time.sleep(0.2)
    return left
