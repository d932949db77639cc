"""``introspect reproduce``: the whole pipeline (:mod:`.plan`) into one sweep folder, resumable.

Every job writes one artifact under the sweep folder and is skipped when that artifact is
complete, so a killed ``reproduce`` goes on where it stopped and never redoes a finished run.
The folder is checked, locked, and checked again (it holds nothing, or a sweep of exactly this
preset); SIGTERM stops the sweep as Ctrl-C does. Jobs run on a launcher (:mod:`.launchers`);
each job's cost goes to ``costs/``; at the end the statistics and the report are built, by the
:class:`SweepAnalysis` the caller gives (``experiments/jobs.py``: :data:`~.build.REPORTING`): the sweep
engine itself knows nothing of statistics or reports.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar

from introspect import signals
from introspect.choreographer.config import ChoreographerConfig
from introspect.errors import MachineFault, UsageError
from introspect.experiments.config import SweepConfig
from introspect.experiments.layout import RUNS_GLOB, RunKey, SweepLayout
from introspect.experiments.presets import Preset, with_earlier_values
from introspect.experiments.sweep.cost import SweepLog
from introspect.experiments.sweep.execute import Fault, JobReturn
from introspect.experiments.sweep.failures import FailedJob
from introspect.experiments.sweep.launchers import make_launcher
from introspect.experiments.sweep.plan import (
    ChoreographerSpec,
    Job,
    MonitorSpec,
    PredictSpec,
    SweepPlan,
    VideoSpec,
    plan,
)
from introspect.experiments.sweep.progress import SweepProgress
from introspect.experiments.sweep.schedule import run_graph
from introspect.fileio import atomic_write_json, check_writable_dir, os_fault
from introspect.loading import read_json, read_json_dict
from introspect.locks import DirectoryLock
from introspect.monitor.tasks import StateTables
from introspect.options import flag_of
from introspect.rundir import CONFIG_FILE, MACHINE_KEY, MODEL_FILE, RESULT_FILE


# ----------------------------------------------------------------------------- is this folder the preset's?
def run_mismatch(root: Path, job: Job) -> str | None:
    """Why the choreographer run folder of ``job`` is not the run the preset asks for there (its
    ``config.json`` differs: the flags named), or None if it is (or holds no config yet)."""
    if not isinstance(job.spec, ChoreographerSpec):
        return None
    path = root / job.output_dir / CONFIG_FILE
    try:
        if not path.is_file():
            return None
        old = read_json(path, "run config")
    except (OSError, MachineFault):  # unreadable: the run's loading says so, as for any unreadable run
        return None
    except UsageError as exc:
        return str(exc)
    if not isinstance(old, dict):
        return f"its {CONFIG_FILE} holds a JSON {type(old).__name__}, not a run config"
    want = job.spec.identity()
    old = {**ChoreographerConfig.EARLIER_VALUES, **{k: v for k, v in old.items() if k != MACHINE_KEY}}
    diff = sorted(k for k in set(old) | set(want) if old.get(k) != want.get(k))
    if not diff:
        return None
    return ("not the run the preset asks for there: its config.json differs in "
            + ", ".join(f"{flag_of(ChoreographerConfig, k)} ({old.get(k)!r}, the preset: {want.get(k)!r})"
                        for k in diff))


def unplanned_runs(root: Path, jobs: Sequence[Job]) -> list[str]:
    """Run folders under ``runs/`` that the plan's ``jobs`` do not hold (listed by the report, never used)."""
    planned = {job.output_dir for job in jobs if isinstance(job.spec, ChoreographerSpec)}
    if not (root / "runs").is_dir():
        return []
    found = {str(p.parent.relative_to(root)) for p in root.glob(f"{RUNS_GLOB}/{CONFIG_FILE}")}
    return sorted(found - planned)


def _preset_difference(old: dict[str, Any], new: dict[str, Any]) -> str:
    diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    return ", ".join(f"{k} {old.get(k)!r} (this command: {new.get(k)!r})" for k in diff[:6]) + \
        (f" and {len(diff) - 6} more" if len(diff) > 6 else "")


def check_sweep_folder(root: Path, preset: Preset, jobs: Sequence[Job]) -> None:
    """``root`` is absent, empty, or holds a sweep of exactly this preset (and its overrides)."""
    try:
        if root.exists() and not root.is_dir():
            raise UsageError(f"--out {root} is not a folder; choose another --out")
        preset_path = SweepLayout(root).preset
        if preset_path.exists():
            old = read_json(preset_path, "preset")
            new = json.loads(json.dumps(asdict(preset)))
            if not isinstance(old, dict):
                raise UsageError(f"{preset_path} holds a JSON {type(old).__name__}, not a preset; choose another --out")
            old = with_earlier_values(old)  # a field added since the folder was made
            if old != new:
                what = (f"preset {new['name']} with other settings" if old.get("name") == new["name"]
                        else f"a different preset ({old.get('name')})")
                raise UsageError(f"{root} holds a run of {what}: {_preset_difference(old, new)}; use the same "
                                 "preset and overrides, or choose another --out")
            for job in jobs:  # a run is skipped as done only if it is the run planned there
                reason = run_mismatch(root, job)
                if reason is not None:
                    raise UsageError(f"{root / job.output_dir} is {reason}; remove that folder to run it again")
        elif root.exists() and any(p.name != ".lock" for p in root.iterdir()):
            raise UsageError(f"{root} is not empty and holds no reproduce run; choose another --out")
    except OSError as exc:
        raise os_fault(exc, "read the run folder", root) from None


# ----------------------------------------------------------------------------- what the sweep asks of the analysis
class AnalysisOutcome(Protocol):
    """What an analysis of a sweep made: it lists the runs it found failed, and says where its report is."""

    @property
    def failed(self) -> list[str]: ...

    def to_json(self) -> dict[str, Any]: ...


R = TypeVar("R", bound=AnalysisOutcome)
R_co = TypeVar("R_co", bound=AnalysisOutcome, covariant=True)


class SweepAnalysis(Protocol[R_co]):
    """The statistics a sweep needs and cannot make itself: the variant its video shows, and the report."""

    def best_variant(self, root: Path, planned: SweepPlan) -> str:
        """Experiment 2's best variant by mean success among the finished runs (``bbrl`` if none)."""
        ...

    def report(self, root: Path, planned: SweepPlan, *, wall_time: float, command: str,
               failed_jobs: Sequence[FailedJob]) -> R_co:
        """Summary and report of the finished runs."""
        ...


@dataclass(frozen=True)
class SweepOutcome(Generic[R]):
    """What ``reproduce`` did: its analysis's outcome (the report, the summary), the jobs that failed with
    their faults in one line each, and the session's wall time."""

    analysis: R
    failed_jobs: list[str]
    failures: dict[str, str]
    wall_seconds: float

    @property
    def failed(self) -> list[str]:
        """The failed jobs, then the failed runs the analysis found."""
        return self.failed_jobs + self.analysis.failed

    def to_json(self) -> dict[str, Any]:
        """The command line's record (``--json``)."""
        return {**self.analysis.to_json(), "failed": self.failed, "failures": dict(self.failures),
                "wall_seconds": self.wall_seconds}


def prepare_video(root: Path, planned: SweepPlan, job: Job, analysis: SweepAnalysis[Any]) -> Job | None:
    """The video job, once the experiment-2 runs are done: a GIF of one evaluation episode of the
    best variant (by mean success), or None when that variant's seed-0 run did not finish."""
    spec = job.spec
    if not isinstance(spec, VideoSpec):
        raise TypeError(f"job {job.key} is not the video job")
    run = RunKey(2, 0.0, analysis.best_variant(root, planned), 0).folder
    if not (root / run / RESULT_FILE).exists():
        return None
    inputs = tuple(x for x in (spec.behaviours, f"{run}/{MODEL_FILE}", f"{run}/{CONFIG_FILE}") if x)
    return replace(job, spec=replace(spec, run=run), inputs=inputs)


def _record_ids(jobs: Sequence[Job], records: Sequence[str]) -> set[tuple[str, float]]:
    """Monitored records (their jobs' keys) as the tables name them: each controller's label and noise level."""
    specs = {j.key: j.spec for j in jobs if isinstance(j.spec, MonitorSpec)}
    return {(specs[r].label, specs[r].config.noise) for r in records}


def _records_read(root: Path, job: Job) -> set[tuple[str, float]] | None:
    """The records a tables job's finished tables read; None when there are none (or none it can read:
    they are made again)."""
    path = root / job.done_file
    if not path.exists():
        return None
    try:
        tables = StateTables.from_json(read_json_dict(path, "prediction tables"))
    except (UsageError, ValueError, TypeError):  # not JSON, or not a tables record
        return None
    return {(r.controller, r.noise) for r in tables.records}


def complete(root: Path, jobs: Sequence[Job], job: Job) -> bool:
    """Is the job's artifact complete? A tables job's is when its tables read every record it plans: tables
    made while a record was missing (it failed) are made again once that record is."""
    if not isinstance(job.spec, PredictSpec):
        return job.done(root)
    return _records_read(root, job) == _record_ids(jobs, job.spec.records)


def prepare_tables(root: Path, jobs: Sequence[Job], job: Job) -> Job | None:
    """An experiment-4 tables job, once the monitored records are made: it reads those that were (a failed
    one is left out), or is skipped (None) when none was or when its tables of these records exist."""
    spec = job.spec
    if not isinstance(spec, PredictSpec):
        raise TypeError(f"job {job.key} is not a tables job")
    by_key = {j.key: j for j in jobs}
    made = tuple(r for r in spec.records if by_key[r].done(root))
    if not made or _records_read(root, job) == _record_ids(jobs, made):
        return None
    ready = replace(spec, records=made)
    return replace(job, spec=ready, inputs=ready.inputs())


def _prepared(root: Path, planned: SweepPlan, job: Job, analysis: SweepAnalysis[Any]) -> Job | None:
    """A job as it is submitted: the video and the tables are told what to read once it exists; a monitored
    record of a run that failed is skipped (None)."""
    if isinstance(job.spec, VideoSpec):
        return prepare_video(root, planned, job, analysis)
    if isinstance(job.spec, PredictSpec):
        return prepare_tables(root, planned.jobs, job)
    if isinstance(job.spec, MonitorSpec) and job.spec.run in job.needs \
            and not next(j for j in planned.jobs if j.key == job.spec.run).done(root):
        return None  # its controller's run failed: no record of it (the tables read the others)
    return job


# ----------------------------------------------------------------------------- running it
def _raise_fatal(jobs: Sequence[Job], returns: list[JobReturn]) -> None:
    """A failed job later stages cannot do without (a broken upstream artifact): the sweep ends with it,
    a MachineFault when the machine is to blame, else a UsageError."""
    kinds = {j.key: j.kind for j in jobs}
    fatal = [r for r in returns if r.failed and not kinds[r.key].optional]
    if fatal:
        first, fault = fatal[0], fatal[0].fault
        assert fault is not None  # a failed return carries its fault (JobReturn)
        raise (MachineFault if fault.machine else UsageError)(f"job {first.key} failed: {fault.error}")


def failed_jobs(jobs: Sequence[Job], returns: list[JobReturn]) -> list[FailedJob]:
    """The jobs that failed among ``returns``, each with its fault, in the plan's order."""
    by_key = {j.key: j for j in jobs}
    order = {j.key: i for i, j in enumerate(jobs)}
    out = []
    for r in sorted((r for r in returns if r.failed), key=lambda r: order.get(r.key, len(order))):
        job = by_key.get(r.key)
        fault = r.fault or Fault("UnknownError", "the job returned no fault")
        out.append(FailedJob(key=r.key, kind=job.kind.value if job else "", output=job.output_dir if job else "",
                             exception=fault.exception, message=fault.message, machine=fault.machine))
    return out


def _say_failed(failed: list[FailedJob]) -> None:
    """One line on stderr per failed job, with its fault (the summary and the report hold them too)."""
    for f in failed:
        blame = " (the machine)" if f.machine else ""
        sys.stderr.write(f"warning: job {f.key} failed{blame}: {' '.join(f.error.split())}\n")


def reproduce(config: SweepConfig, out: str | Path, analysis: SweepAnalysis[R], progress: bool = True,
              command: str = "") -> SweepOutcome[R]:
    """Run (or resume) the whole pipeline into ``out``, then ``analysis``'s report; returns it, what failed,
    and why each job that failed did (``failures``: job key -> its fault, in one line)."""
    config.validate()
    preset = config.settings()
    workers = config.workers or os.cpu_count() or 1
    root = Path(out)
    planned = plan(preset)  # the sweep's one plan: every step below reads it
    jobs = planned.jobs
    check_sweep_folder(root, preset, jobs)
    check_writable_dir(root, "run folder")

    start = time.time()
    with signals.sigterm_as_interrupt(), DirectoryLock(root):
        check_sweep_folder(root, preset, jobs)  # again, under the lock
        atomic_write_json(SweepLayout(root).preset, asdict(preset))
        done_before = [j for j in jobs if complete(root, jobs, j)]
        launcher = make_launcher(config.backend, workers, config.ray_address)
        log = SweepLog(root, launcher.slots, start)
        view = SweepProgress(jobs, done_before) if progress else None

        def prepare(job: Job) -> Job | None:
            if view is not None:
                view.started(job)
            return _prepared(root, planned, job, analysis)

        def on_end(job: Job, returned: JobReturn | None) -> None:
            if returned is not None:
                log.job_finished(returned.cost)
            if view is not None:
                view.ended(job, returned is not None and returned.failed)

        finished = False
        try:
            returns = run_graph(jobs, root, launcher, is_done=lambda j: complete(root, jobs, j), prepare=prepare,
                                on_end=on_end)
            finished = True
        finally:
            # Interrupted (Ctrl-C, SIGTERM) or failed: the workers are stopped and waited for while the
            # lock is still held, so nothing writes into the folder once it is released. A second
            # Ctrl-C meanwhile is ignored.
            with signals.ignored(*signals.STOPPING):
                if finished:
                    launcher.close()
                else:
                    launcher.abort()
                with contextlib.suppress(Exception):
                    log.save()  # the session's wall: from the start to the last job's result (not the pool's exit)
                if view is not None:
                    view.close()
        _raise_fatal(jobs, returns)
        failed = failed_jobs(jobs, returns)
        _say_failed(failed)
        wall = time.time() - start
        report = analysis.report(root, planned, wall_time=wall, command=command, failed_jobs=failed)
    return SweepOutcome(report, [r.key for r in returns if r.failed], {f.key: f.error for f in failed},
                        round(wall, 1))


__all__ = ["AnalysisOutcome", "SweepAnalysis", "SweepConfig", "SweepOutcome", "complete", "failed_jobs",
           "prepare_tables", "prepare_video", "reproduce", "run_mismatch", "unplanned_runs"]
