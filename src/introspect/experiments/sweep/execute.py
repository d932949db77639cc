"""Run one job in this process (a pool worker, a Ray task, or the caller) and say how it went.

:func:`run_job` never raises for a job's own failure: it returns a :class:`JobReturn` whose
:class:`Fault` keeps what the sweep's failure policy needs of the exception (is it the machine's?)
as a field, so nothing has to be read back from a message after the trip between processes.
"""

from __future__ import annotations

import contextlib
import os
import platform
import shutil
import time
import traceback
from dataclasses import dataclass
from functools import singledispatch
from pathlib import Path

import torch

from introspect.behaviours.io import load_behaviours
from introspect.behaviours.jobs import train_behaviours
from introspect.choreographer.jobs import run_choreographer
from introspect.errors import InUseError, MachineFault
from introspect.experiments.sweep.cost import JobCost, PhysicsMeter
from introspect.experiments.sweep.plan import (
    ActivationsSpec,
    BehavioursSpec,
    ChoreographerSpec,
    Job,
    JobSpec,
    JobStatus,
    MonitorSpec,
    PredictSpec,
    TsneSpec,
    VAESpec,
    VideoSpec,
)
from introspect.experiments.video import render_episode
from introspect.introspection.experiment1 import tsne_job
from introspect.introspection.jobs import collect_activations, train_vae_job
from introspect.monitor.jobs import monitor, predict_state
from introspect.rundir import RunDir


@dataclass(frozen=True)
class Fault:
    """Why a job failed: the exception's class name, its message's first line, and whether the
    machine (the disk, the memory, a dead worker) rather than the job's input is to blame."""

    exception: str  # the exception's class name, e.g. "ValueError"
    message: str  # its message's first line
    machine: bool = False

    @classmethod
    def of(cls, exc: BaseException) -> Fault:
        lines = str(exc).strip().splitlines()
        return cls(type(exc).__name__, lines[0] if lines else "", isinstance(exc, (MachineFault, MemoryError)))

    @property
    def error(self) -> str:
        """One line for people: "ValueError: ..."."""
        return f"{self.exception}: {self.message}" if self.message else self.exception


@dataclass(frozen=True)
class JobReturn:
    key: str
    status: JobStatus
    fault: Fault | None = None
    cost: JobCost | None = None

    @property
    def failed(self) -> bool:
        return self.status is JobStatus.FAILED


def worker_died(job: Job, exc: BaseException) -> JobReturn:
    """The return of a job whose worker process died under it (killed for memory, a crash in native code):
    ``exc`` is what the launcher got instead of the job's return; the machine is to blame."""
    fault = Fault.of(exc)
    return JobReturn(job.key, JobStatus.FAILED,
                     Fault(fault.exception, f"its worker process died ({fault.message or 'no message'})", machine=True))


# ----------------------------------------------------------------------------- what each kind runs
def _behaviours_path(root: Path, rel: str | None) -> Path | None:
    return root / rel if rel else None  # None: the shipped behaviours


@singledispatch
def run_spec(spec: JobSpec, root: Path, key: str) -> None:
    raise TypeError(f"no job body for {type(spec).__name__}")


@run_spec.register
def _(spec: BehavioursSpec, root: Path, key: str) -> None:
    train_behaviours(spec.config, root / spec.out, progress=False)


@run_spec.register
def _(spec: ActivationsSpec, root: Path, key: str) -> None:
    collect_activations(_behaviours_path(root, spec.behaviours), root / spec.out, spec.config)


@run_spec.register
def _(spec: VAESpec, root: Path, key: str) -> None:
    train_vae_job(root / spec.data, root / spec.out, spec.config)


@run_spec.register
def _(spec: TsneSpec, root: Path, key: str) -> None:
    tsne_job(root / spec.data, root / spec.vae, root / spec.out, spec.config)


@run_spec.register
def _(spec: ChoreographerSpec, root: Path, key: str) -> None:
    net = load_behaviours(_behaviours_path(root, spec.behaviours))
    run_choreographer(spec.config, root / spec.out, net, root / spec.vae if spec.vae else None, progress=False,
                      provenance=spec.provenance())


@run_spec.register
def _(spec: VideoSpec, root: Path, key: str) -> None:
    if spec.run is None:  # the sweep names the run before the job starts (sweep.py)
        raise ValueError(f"video job {key}: no run to show")
    render_episode(root / spec.out, run_dir=root / spec.run, behaviours=_behaviours_path(root, spec.behaviours))


def _start_over(out: Path) -> None:
    """An unfinished output folder of a job that remakes it whole (no done file in it yet): removed, so the
    job writes into an empty one."""
    if out.is_symlink():
        raise ValueError(f"{out} is a symbolic link; the sweep writes its own folders: remove it")
    if out.is_dir():
        shutil.rmtree(out)


@run_spec.register
def _(spec: MonitorSpec, root: Path, key: str) -> None:
    _start_over(root / spec.out)
    monitor(root / spec.out, root / spec.vae, spec.config, behaviours=_behaviours_path(root, spec.behaviours),
            run=root / spec.run if spec.run else None, label=spec.label, origin=root)


@run_spec.register
def _(spec: PredictSpec, root: Path, key: str) -> None:
    if not spec.records:  # the sweep names the records that exist before the job starts (engine.py)
        raise ValueError(f"prediction job {key}: no monitored records to read")
    _start_over(root / spec.out)
    predict_state([root / r for r in spec.records], root / spec.out, spec.config,
                  vae=root / spec.vae if spec.vae else None, origin=root)


def run_job(job: Job, root: str | Path) -> JobReturn:
    """Run ``job`` with its files under ``root``; its cost (wall, CPU, env steps, physics) comes back with it."""
    wall0, cpu0, started = time.perf_counter(), time.process_time(), time.time()

    torch.set_num_threads(1)  # one process per core: more threads only oversubscribe
    root = Path(root)
    meter = PhysicsMeter() if job.kind.steps_env else None
    fault = None
    try:
        with meter if meter is not None else contextlib.nullcontext():
            run_spec(job.spec, root, job.key)
    except Exception as exc:  # noqa: BLE001 -- a failed run must not stop the sweep (Ctrl-C still does)
        fault = Fault.of(exc)
        run = RunDir(root / job.output_dir, "choreographer run")
        if isinstance(job.spec, ChoreographerSpec) and run.path.is_dir() and not run.failed.exists() \
                and not isinstance(exc, InUseError):  # a run another process holds is not this one's failure
            run.fail(fault.error + "\n\n" + traceback.format_exc())
    status = JobStatus.DONE if fault is None else JobStatus.FAILED
    cost = JobCost(key=job.key, kind=job.kind, status=status,
                   wall_seconds=round(time.perf_counter() - wall0, 3),
                   cpu_seconds=round(time.process_time() - cpu0, 3), env_steps=meter.steps if meter else 0,
                   physics_seconds=round(meter.seconds, 3) if meter else None, expected_steps=job.expected_steps,
                   started=round(started, 3), pid=os.getpid(), host=platform.node())
    return JobReturn(job.key, status, fault, cost)
