"""The default launcher: a process pool on this machine, one worker per core (spawned: no forked torch state).

Workers ignore Ctrl-C (started with SIGINT blocked, so not even their start-up sees it): the driver
stops them with :meth:`LocalLauncher.abort`, which waits for them before the sweep folder's lock goes.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path
from types import FrameType

from tqdm import tqdm

from introspect import signals
from introspect.experiments.sweep.execute import JobReturn, run_job, worker_died
from introspect.experiments.sweep.plan import Job


def _warm_up() -> None:
    """Nothing: a fresh worker imports this module for its initializer, and with it every stage (through
    ``execute``), so a worker started by this task gets ready while the first job (often one that
    everything needs, the behaviours) runs, instead of waiting cold."""


_IN_JOB = False  # a worker: is a job running (SIGTERM then unwinds it) or is it idle (it exits at once)?


class _StopWorker(BaseException):
    """Raised in a worker by SIGTERM: unwinds the job (temp files removed), then the worker exits.
    Not an Exception: ``run_job`` must not report it as the job's failure."""


def _worker_sigterm(signum: int, frame: FrameType | None) -> None:
    if not _IN_JOB:
        os._exit(0)
    raise _StopWorker


RESEND_SECONDS = 0.05  # a stop that landed in a callback is sent again this much later, after the callback


def _stop_unraisable(unraisable: sys.UnraisableHookArgs) -> None:
    """A SIGTERM whose :class:`_StopWorker` was raised where Python cannot raise it (a weakref callback, a
    finalizer: it would print the traceback and go on with the job): not printed, and the signal is sent
    again a moment later (from a timer thread: sent from here, it would land in this hook), to unwind the
    job once the callback has returned. Any other unraisable exception is printed as Python does."""
    if isinstance(unraisable.exc_value, _StopWorker):
        threading.Timer(RESEND_SECONDS, os.kill, (os.getpid(), signal.SIGTERM)).start()
    else:
        sys.__unraisablehook__(unraisable)


def _worker_init(parent: int) -> None:
    """In each pool worker: Ctrl-C is the driver's to handle (it stops the workers); SIGTERM stops
    the worker quietly; the worker also stops if the driver dies (Linux), so no orphan writes on."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked since the driver spawned us
    signal.signal(signal.SIGTERM, _worker_sigterm)
    sys.unraisablehook = _stop_unraisable
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 -- not Linux: the driver's signal handling still stops us
        pass
    if os.getppid() != parent:  # the driver died before prctl
        os._exit(0)
    try:  # tqdm's default lock is a multiprocessing semaphore, which a stopped worker would leak
        tqdm.set_lock(threading.RLock())
    except Exception:  # noqa: BLE001 -- a tqdm without set_lock: its default lock it is
        pass


def _run_in_worker(job: Job, root: str) -> JobReturn:
    """:func:`run_job` in a pool worker; a SIGTERM meanwhile ends the worker after unwinding the job."""
    global _IN_JOB
    _IN_JOB = True
    try:
        return run_job(job, root)
    except _StopWorker:
        os._exit(0)
    finally:
        _IN_JOB = False


@contextlib.contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in this thread meanwhile: a process started now inherits the block (through
    exec), so a Ctrl-C during its start-up stays pending until it ignores SIGINT; here it is
    delivered when the block ends (not lost)."""
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (AttributeError, OSError, ValueError):
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


class LocalLauncher:
    """A process pool of ``workers`` processes on this machine."""

    def __init__(self, workers: int) -> None:
        self.slots = workers
        self.running: dict[Future[JobReturn], Job] = {}
        self.pool = self._start_pool()

    def _start_pool(self) -> ProcessPoolExecutor:
        pool = ProcessPoolExecutor(max_workers=self.slots, mp_context=get_context("spawn"),
                                   initializer=_worker_init, initargs=(os.getpid(),))
        with _sigint_blocked():
            for _ in range(self.slots):  # start every worker now (the pool would start them one job at a time)
                pool.submit(_warm_up)
        return pool

    def submit(self, job: Job, root: Path) -> None:
        with _sigint_blocked():  # a worker that exited normally is replaced by the pool here
            try:
                future = self.pool.submit(_run_in_worker, job, str(root))
            except BrokenProcessPool:
                # A worker died (killed for memory, a crash in native code): the pool ended every job it
                # ran (each returns as failed from wait_any) and takes no more. A new pool takes the rest.
                self.pool.shutdown(wait=True, cancel_futures=True)
                self.pool = self._start_pool()
                future = self.pool.submit(_run_in_worker, job, str(root))
            self.running[future] = job

    def wait_any(self) -> list[tuple[Job, JobReturn]]:
        done, _ = wait(list(self.running), return_when=FIRST_COMPLETED)
        out = []
        for f in done:
            job = self.running.pop(f)
            try:
                out.append((job, f.result()))
            except Exception as exc:  # noqa: BLE001 -- a worker died (OOM, a crash in native code): that job failed
                out.append((job, worker_died(job, exc)))
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)

    def abort(self, timeout: float = 30.0) -> None:
        """Stop now: SIGTERM to every worker (a running job unwinds, its checkpoint stays), wait for
        them (SIGKILL after ``timeout`` seconds). Ctrl-C and SIGTERM are ignored meanwhile."""
        with signals.ignored(*signals.STOPPING):
            procs = list((getattr(self.pool, "_processes", None) or {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                with contextlib.suppress(Exception):
                    p.terminate()
            deadline = time.time() + timeout
            for p in procs:
                with contextlib.suppress(Exception):
                    p.join(max(0.0, deadline - time.time()))
                    if p.is_alive():
                        p.kill()
                        p.join(5)
            self.running.clear()
