"""The experiments stage's entry points, called by the CLI: the sweep, the report, a video, the bench.

(The sweep's own jobs call the earlier stages' ``jobs`` modules.)
"""

from pathlib import Path

from introspect.errors import InUseError, UsageError
from introspect.experiments.bench import BenchConfig, run_bench
from introspect.experiments.bench_result import format_bench
from introspect.experiments.build import build
from introspect.experiments.presets import PRESET_FILE
from introspect.experiments.projection import format_projection
from introspect.experiments.render import RenderConfig, render_episode
from introspect.experiments.sweep import SweepConfig, reproduce
from introspect.fileio import DirectoryLock


def plan_sweep(config: SweepConfig):
    """``introspect reproduce --plan``: the preset's projection on ``--workers`` (runs nothing, writes nothing)."""
    import os

    from introspect.experiments.projection import plan_preset

    config.validate()
    return plan_preset(config.settings(), config.workers or os.cpu_count() or 1, config.rates)


def report(root: str | Path, **kw) -> dict:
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

__all__ = ["BenchConfig", "RenderConfig", "SweepConfig", "format_bench", "format_projection", "plan_sweep",
           "render_episode", "report", "reproduce", "run_bench"]
