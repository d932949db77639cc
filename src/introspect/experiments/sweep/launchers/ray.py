"""The same jobs as Ray tasks: a job's input files travel with it and its output files come back
to the driver, so the cluster needs no shared disk.

Tasks are submitted when their job is ready, at most one per CPU of the cluster, so the
scheduler's longest-chain-first order holds here too.

A local instance (no ``--ray-address``) is started without the dashboard, and with a small watcher
process beside it: Ray's per-node agents (``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``), which
Ray starts whatever the options, outlive a driver killed by SIGKILL for a minute or more; when the
driver ends, however it ends, the watcher stops every process the instance started.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from introspect import signals
from introspect.errors import UsageError
from introspect.experiments.sweep.execute import JobReturn, run_job, worker_died
from introspect.experiments.sweep.launchers import _watcher
from introspect.experiments.sweep.plan import Job
from introspect.fileio import atomic_write_bytes, os_fault


def _input_bytes(root: Path, rel: str) -> bytes:
    """The bytes of the job input ``root/rel``, read without following a symbolic link (a link's target,
    which may lie outside the sweep folder, is never shipped)."""
    path = root / rel
    for part in [*reversed(Path(rel).parents[:-1]), Path(rel)]:
        if (root / part).is_symlink():
            raise UsageError(f"refusing to send {root / part} to a worker: it is a symbolic link (to "
                             f"{os.readlink(root / part)}); a sweep folder's files are its own: remove the link")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as f:
            return f.read()
    except OSError as exc:
        raise os_fault(exc, "read", path) from None


def _run_remote(job: Job, files: dict[str, bytes]) -> tuple[JobReturn, dict[str, bytes]]:
    """Ray task: materialise the inputs in a private folder, run, send the outputs back."""
    with tempfile.TemporaryDirectory(prefix="introspect-job-") as tmp:
        root = Path(tmp)
        for rel, data in files.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(data)
        returned = run_job(job, root)
        outputs: dict[str, bytes] = {}
        out_dir = root / job.output_dir
        if out_dir.exists():
            paths = [out_dir] if out_dir.is_file() else [p for p in out_dir.rglob("*")
                                                          if p.is_file() and not p.is_symlink()]
            for p in paths:
                rel = str(p.relative_to(root))
                if rel not in files:
                    outputs[rel] = p.read_bytes()
        return returned, outputs


# ----------------------------------------------------------------------------- the local instance's processes
def _start_watcher(roots: set[int]) -> tuple[Any, int] | None:
    """The watcher (:mod:`._watcher`) of the processes ``roots`` and those below them, held by a pipe only this
    process writes to; None where processes cannot be listed. In a process session of its own, so that a signal to
    the driver's process group spares it."""

    if not roots or not _watcher.processes():
        return None
    read, write = os.pipe()  # not inherited: no other process holds the write end open
    try:
        proc = subprocess.Popen([sys.executable, _watcher.__file__, *map(str, sorted(roots))], stdin=read,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    except OSError:
        os.close(write)
        return None
    finally:
        os.close(read)
    return proc, write


class RayLauncher:
    """Jobs as Ray tasks on the cluster at ``address`` (default: a local one of ``workers`` CPUs)."""

    def __init__(self, address: str | None, workers: int):
        try:
            import ray
        except ImportError:
            raise UsageError("--backend ray needs Ray: pip install 'introspect[ray]'") from None
        self.ray = ray
        self.watcher = None
        if not ray.is_initialized():
            # "local": a new instance even where a cluster runs on this machine (Ray would join it)
            kw = {"address": address} if address else {"address": "local", "num_cpus": workers}
            before = _watcher.children_of(os.getpid())
            ray.init(include_dashboard=False, log_to_driver=False, **kw)
            if not address:  # a local instance: its processes are this one's new children, and below
                self.watcher = _start_watcher(_watcher.children_of(os.getpid()) - before)
        self.slots = max(1, int(ray.cluster_resources().get("CPU", workers)))
        self.remote = ray.remote(num_cpus=1)(_run_remote)
        self.running: dict[Any, tuple[Job, Path]] = {}

    def submit(self, job: Job, root: Path) -> None:
        files = {rel: _input_bytes(Path(root), rel) for rel in job.inputs}
        self.running[self.remote.remote(job, files)] = (job, Path(root))

    def wait_any(self) -> list[tuple[Job, JobReturn]]:
        done, _ = self.ray.wait(list(self.running), num_returns=1)
        out = []
        for ref in done:
            job, root = self.running.pop(ref)
            try:
                returned, files = self.ray.get(ref)
            except Exception as exc:  # noqa: BLE001 -- the task's worker died
                returned, files = worker_died(job, exc), {}
            # the done-file last: a kill in between leaves a run that is redone, never a half one
            for rel in sorted(files, key=lambda r: r == job.done_file):
                atomic_write_bytes(root / rel, files[rel])
            out.append((job, returned))
        return out

    def close(self) -> None:
        pass

    def abort(self) -> None:
        """Cancel the running tasks (their outputs never come back, so nothing is written)."""
        with signals.ignored(*signals.STOPPING):
            for ref in list(self.running):
                with contextlib.suppress(Exception):
                    self.ray.cancel(ref, force=True)
            self.running.clear()
