"""The watcher of a local Ray instance: it ends the instance's processes once the driver has ended.

Run as a script (``python _watcher.py PID ...``, importing nothing of the package, so it starts in
milliseconds): it records the processes ``PID ...`` (the ones ``ray.init`` started) and every process
below them while its stdin is open, and when stdin ends (the driver exited, or was killed by SIGKILL)
it stops the recorded processes still running: SIGTERM, then SIGKILL. Linux (``/proc``); elsewhere
:func:`processes` finds nothing and the launcher starts no watcher.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time


def proc_stat(pid: int) -> tuple[str, int, int] | None:
    """(state, parent pid, start time) of a process, or None if there is none."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            data = f.read()
        fields = data[data.rindex(b")") + 2:].split()  # after the command name, which may hold spaces
        return fields[0].decode(), int(fields[1]), int(fields[19])
    except (OSError, ValueError, IndexError):
        return None


def processes() -> dict[int, tuple[str, int, int]]:
    """Every process: pid -> (state, parent pid, start time); {} where there is no ``/proc``."""
    try:
        pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
    except OSError:
        return {}
    return {pid: st for pid in pids if (st := proc_stat(pid)) is not None}


def children_of(pid: int) -> set[int]:
    """The child processes of ``pid``."""
    return {p for p, (_, ppid, _) in processes().items() if ppid == pid}


def descendants(roots: set[int]) -> dict[int, int]:
    """``roots`` and every process below them: pid -> start time (which tells a reused pid apart)."""
    procs = processes()
    children: dict[int, list[int]] = {}
    for pid, (_, ppid, _) in procs.items():
        children.setdefault(ppid, []).append(pid)
    found: dict[int, int] = {}
    todo = [r for r in roots if r in procs]
    while todo:
        pid = todo.pop()
        if pid not in found:
            found[pid] = procs[pid][2]
            todo += children.get(pid, [])
    return found


def still_running(procs: dict[int, int]) -> dict[int, int]:
    """Those of ``procs`` (pid -> start time) that still run: the same process, not a zombie."""
    out = {}
    for pid, started in procs.items():
        st = proc_stat(pid)
        if st is not None and st[2] == started and st[0] != "Z":
            out[pid] = started
    return out


def stop(procs: dict[int, int], grace: float = 3.0) -> None:
    """SIGTERM to each of ``procs`` still running, SIGKILL to those left after ``grace`` seconds."""
    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 1.0)):
        for pid in still_running(procs):
            try:
                os.kill(pid, sig)
            except OSError:
                pass
        deadline = time.time() + wait
        while still_running(procs) and time.time() < deadline:
            time.sleep(0.05)


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's; this one waits for its end
    started = {pid: st[2] for pid in map(int, argv) if (st := proc_stat(pid)) is not None}
    seen: dict[int, int] = {}
    lock = threading.Lock()

    def record() -> None:  # a root whose pid now names another process is no longer followed
        while True:
            found = descendants(set(still_running(started)))
            with lock:
                seen.update(found)
            time.sleep(0.5)

    threading.Thread(target=record, daemon=True).start()
    try:
        sys.stdin.buffer.read()
    except OSError:
        pass
    found = descendants(set(still_running(started)))
    with lock:
        seen.update(found)
        procs = dict(seen)
    stop(procs)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
