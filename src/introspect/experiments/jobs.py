"""The experiments stage's entry points, called by the CLI: the sweep, the report, a video, the bench.

(The sweep's own jobs call the earlier stages' ``jobs`` modules.)
"""

import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from introspect.errors import InUseError, UsageError
from introspect.experiments.analysis.build import REPORTING, BuiltReport, build
from introspect.experiments.analysis.report import REPORT_HTML, REPORT_MD, SUMMARY_JSON
from introspect.experiments.analysis.report.numbers import WallTime
from introspect.experiments.bench.measure import BenchConfig, measure_rates, run_bench
from introspect.experiments.bench.projection import (
    CALIBRATION_EPISODES,
    Projection,
    busy_note,
    duration_text,
    format_projection,
    project,
    rates_from_bench,
    remaining_seconds,
)
from introspect.experiments.bench.result import format_bench
from introspect.experiments.presets import PRESET_FILE, PRESETS
from introspect.experiments.sweep.engine import SweepConfig, SweepOutcome, check_sweep_folder, complete
from introspect.experiments.sweep.engine import reproduce as run_sweep
from introspect.experiments.sweep.plan import plan
from introspect.experiments.video import RenderConfig, render_episode
from introspect.fileio import check_writable_dir
from introspect.locks import DirectoryLock
from introspect.machine import current_load


def plan_sweep(config: SweepConfig, out: str | Path | None = None) -> Projection:
    """``introspect reproduce --plan``: the preset's projection on ``--workers`` at the rates of ``--rates``
    (a bench file) or of a calibration in this process (the bench's own measurements); with ``out``, a sweep
    folder of that preset, also what its unfinished jobs need. Runs no job, writes nothing."""
    config.validate()
    preset = config.settings()
    done = None
    if out is not None and Path(out).is_dir():
        jobs = plan(preset).jobs
        check_sweep_folder(Path(out), preset, jobs)  # another preset's folder is refused, as reproduce would
        done = {j.key for j in jobs if complete(Path(out), jobs, j)}
    t = time.perf_counter()
    rates = rates_from_bench(config.rates) if config.rates else measure_rates(CALIBRATION_EPISODES)
    p = project(preset, config.workers or os.cpu_count() or 1, rates, done)
    if not config.rates:  # rates measured here and now: how loaded the cores were says what they are worth
        p.rates = replace(rates, source=f"calibration, {time.perf_counter() - t:.0f} s")
        load = current_load()
        if load is not None:
            p.load_average, p.cores = load.average, load.cores
    return p


def starting_line(config: SweepConfig, out: str | Path) -> str:
    """What ``introspect reproduce`` says before it starts: the preset, its jobs (those left, when resuming)
    and ``--plan``'s projection of them on this machine (its calibration, a few seconds). The sweep's own
    checks of its options and folder run first, so bad input is refused before a word or a calibration."""
    config.validate()
    preset = config.settings()
    workers = config.workers or os.cpu_count() or 1
    root = Path(out)
    jobs = plan(preset).jobs
    check_sweep_folder(root, preset, jobs)
    check_writable_dir(root, "run folder")
    with DirectoryLock(root):  # a sweep running there is refused now, not after this line
        done = {j.key for j in jobs if complete(root, jobs, j)}
    where = f"the {preset.name} preset into {root}"
    if len(done) == len(jobs):
        return f"introspect reproduce: {where}: all {len(jobs)} jobs are done; rebuilding the report"
    rates = measure_rates(CALIBRATION_EPISODES)
    left = f"{len(jobs) - len(done)} of {len(jobs)} jobs left" if done else f"{len(jobs)} jobs"
    smoke = ""
    if preset.name != "smoke" and not config.preset_file:
        wiring = project(PRESETS["smoke"], workers, rates).wall_seconds
        smoke = f"; --preset smoke, a wiring check, would take {duration_text(wiring)}"
    busy = busy_note(current_load())
    return (f"introspect reproduce: {where}: {left} on {workers} worker{'s' * (workers != 1)}, projected "
            f"{duration_text(remaining_seconds(preset, workers, rates, done))} here (reproduce --plan's estimate)"
            f"{smoke}; {busy + '; ' if busy else ''}Ctrl-C stops it, the same command resumes")


def ending_line(config: SweepConfig, outcome: SweepOutcome[BuiltReport]) -> str:
    """What ``introspect reproduce`` says when it has ended: its wall time, the plan's jobs done, failed and
    skipped (what they needed failed), the runs the report left out, and where the report is."""
    root = outcome.analysis.root
    jobs = plan(config.settings()).jobs
    done = sum(complete(root, jobs, j) for j in jobs)
    failed, runs = len(outcome.failed_jobs), len(outcome.analysis.failed)
    parts = [f"{done} of {len(jobs)} jobs done", f"{failed} failed (their faults are above and in the report)"
             if failed else "none failed"]
    if len(jobs) - done - failed > 0:
        parts.append(f"{len(jobs) - done - failed} not run (what they needed failed)")
    if runs:
        parts.append(f"{runs} run{'s' * (runs != 1)} left out of the statistics")
    return (f"Finished in {WallTime(outcome.wall_seconds)}: {', '.join(parts)}. The report is {root / REPORT_HTML} "
            f"({REPORT_MD} and {SUMMARY_JSON}, its numbers, beside it).")


def reproduce(config: SweepConfig, out: str | Path, progress: bool = True,
              command: str = "") -> SweepOutcome[BuiltReport]:
    """``introspect reproduce``: the sweep (:func:`.sweep.reproduce`: plan, run, resume), then its statistics
    and report (:mod:`.build`); the report, its summary, and what failed."""
    return run_sweep(config, out, REPORTING, progress=progress, command=command)


def report(root: str | Path, **kw: Any) -> BuiltReport:  # kw: build's keyword arguments
    """``introspect report DIR``: statistics and report from the finished runs, under the sweep's lock, so a
    sweep that is still running (its runs unfinished, not failed) is refused rather than misreported."""
    root = Path(root)
    if not (root / PRESET_FILE).is_file():
        return build(root, **kw)  # not a sweep folder (build says what is wrong with it): nothing to lock
    try:
        with DirectoryLock(root):
            return build(root, **kw)
    except InUseError:
        raise UsageError(f"a sweep is running in {root}: report it when it has ended (its unfinished runs "
                         "are not failures)") from None

__all__ = ["BenchConfig", "BuiltReport", "RenderConfig", "SweepConfig", "SweepOutcome", "ending_line", "format_bench",
           "format_projection", "plan_sweep", "render_episode", "report", "reproduce", "run_bench", "starting_line"]
