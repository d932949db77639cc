"""The experiments stage's entry points, called by the CLI: the sweep, the report, a video, the bench.

(The sweep's own jobs call the earlier stages' ``jobs`` modules.)
"""

import os
import time
from dataclasses import replace
from pathlib import Path

from introspect.errors import InUseError, UsageError
from introspect.experiments.analysis.build import REPORTING, BuiltReport, build
from introspect.experiments.bench.measure import BenchConfig, measure_rates, run_bench
from introspect.experiments.bench.projection import (
    CALIBRATION_EPISODES,
    Projection,
    format_projection,
    project,
    rates_from_bench,
)
from introspect.experiments.bench.result import format_bench
from introspect.experiments.presets import PRESET_FILE
from introspect.experiments.sweep.engine import SweepConfig, SweepOutcome
from introspect.experiments.sweep.engine import reproduce as run_sweep
from introspect.experiments.video import RenderConfig, render_episode
from introspect.locks import DirectoryLock


def plan_sweep(config: SweepConfig) -> Projection:
    """``introspect reproduce --plan``: the preset's projection on ``--workers`` at the rates of ``--rates``
    (a bench file) or of a calibration in this process (the bench's own measurements); runs no job, writes
    nothing."""
    config.validate()
    t = time.perf_counter()
    rates = rates_from_bench(config.rates) if config.rates else measure_rates(CALIBRATION_EPISODES)
    p = project(config.settings(), config.workers or os.cpu_count() or 1, rates)
    if not config.rates:
        p.rates = replace(rates, source=f"calibration, {time.perf_counter() - t:.0f} s")
    return p


def reproduce(config: SweepConfig, out: str | Path, progress: bool = True,
              command: str = "") -> SweepOutcome[BuiltReport]:
    """``introspect reproduce``: the sweep (:func:`.sweep.reproduce`: plan, run, resume), then its statistics
    and report (:mod:`.build`); the report, its summary, and what failed."""
    return run_sweep(config, out, REPORTING, progress=progress, command=command)


def report(root: str | Path, **kw) -> BuiltReport:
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

__all__ = ["BenchConfig", "BuiltReport", "RenderConfig", "SweepConfig", "SweepOutcome", "format_bench",
           "format_projection", "plan_sweep", "render_episode", "report", "reproduce", "run_bench"]
