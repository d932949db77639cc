"""``introspect report DIR``: the statistics and the report of a sweep folder, from its finished runs."""

from __future__ import annotations

import os
import platform
from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from introspect.errors import UsageError
from introspect.experiments import layout
from introspect.experiments.analysis.claims import judge
from introspect.experiments.analysis.gather import gather_summary
from introspect.experiments.analysis.meta import RunMeta
from introspect.experiments.analysis.report import REPORT_HTML, REPORT_MD, SUMMARY_JSON, build_report, write_summary
from introspect.experiments.analysis.report.figures import EXP4_FIGURE
from introspect.experiments.analysis.summarize import summarize_experiment2
from introspect.experiments.analysis.summary import SweepSummary
from introspect.experiments.layout import SweepLayout
from introspect.experiments.presets import PRESET_FILE, Preset, preset_from_dict
from introspect.experiments.sweep.failures import FailedJob
from introspect.experiments.sweep.plan import SweepPlan, plan
from introspect.fileio import atomic_write_json, check_writable_dir, os_fault
from introspect.loading import read_json, read_json_dict
from introspect.monitor.jobs import FIGURE_FILE


def _read_preset(root: Path) -> Preset:
    p = SweepLayout(root).preset
    try:
        if not root.is_dir():
            raise UsageError(f"{root} is not a folder")
        os.listdir(root)  # readable?
        if not p.exists():
            raise UsageError(f"{root} holds no reproduce run (no {PRESET_FILE})")
    except OSError as exc:
        raise os_fault(exc, "read the run folder", root) from None
    return preset_from_dict(read_json(p, "preset"), str(p), recorded=True)


def _own_file(path: Path) -> Path:
    """A file of the sweep the report copies and embeds; a symbolic link is refused (its target would be
    published with the report)."""
    if path.is_symlink():
        raise UsageError(f"refusing to read {path}: it is a symbolic link (to {os.readlink(path)}); the "
                         "report shows the sweep's own files: remove the link")
    return path


def _extra_images(where: SweepLayout) -> dict[str, Path]:
    """The sweep's own images the report copies and embeds (the t-SNE, the video), where they exist."""
    paths = {name: _own_file(where / rel) for name, rel in (("fig4_tsne", layout.TSNE_PNG),
                                                          ("video", layout.VIDEO_GIF))}
    return {name: path for name, path in paths.items() if path.exists()}


@dataclass(frozen=True)
class BuiltReport:
    """What ``introspect report`` made: the summary, where it and the report are, and the runs it found failed."""

    root: Path
    summary: SweepSummary

    @property
    def failed(self) -> list[str]:
        return [f.run_dir for f in self.summary.failed]

    def to_json(self) -> dict[str, Any]:
        """The command line's record (``--json``)."""
        return {**report_paths(self.root), "failed": self.failed}


def build(root: Path, preset: Preset | None = None, wall_time: float | None = None, command: str = "",
          failed_jobs: Sequence[FailedJob] = (), planned: SweepPlan | None = None) -> BuiltReport:
    """Statistics and report from the finished runs in ``root``. ``preset``: the sweep's (read from ``root``
    when not given); ``failed_jobs``: the jobs that failed as the sweep ran them (their faults go into the
    summary and the report); ``planned``: the sweep's plan, which holds its preset (planned here when not
    given)."""

    root = Path(root)
    where = SweepLayout(root)
    if planned is None:
        planned = plan(preset if preset is not None else _read_preset(root))
    extra = _extra_images(where)
    check_writable_dir(root, "run folder")
    check_writable_dir(root / layout.FIGURES_DIR, "figures folder")
    summary = gather_summary(root, planned, failed_jobs)
    if summary.experiment4 is not None and summary.experiment4.figure is not None:
        extra[EXP4_FIGURE] = _own_file(where / summary.experiment4.figure / FIGURE_FILE)
    write_summary(root, summary)
    meta = _read_meta(where.meta) if where.meta.exists() else RunMeta()
    cost = summary.sweep_cost
    if cost is not None:  # every session's wall, an interrupted one's too (it never reached this step)
        meta = replace(meta, wall_time=cost.wall_seconds, sessions=cost.sessions)
    elif wall_time is not None:  # no cost record: the finished sessions' own walls
        meta = replace(meta, wall_time=round((meta.wall_time or 0.0) + wall_time, 1))
    if wall_time is not None:
        meta = replace(meta, command=command or meta.command or "")
    meta = replace(meta, preset=planned.preset.name, machine=f"{platform.machine()}, {os.cpu_count()} cores, "
                   f"{platform.system()} {platform.release()}, Python {platform.python_version()}",
                   date=datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    atomic_write_json(where.meta, meta.to_json())
    build_report(root, summary, judge(summary), meta, extra)
    return BuiltReport(root, summary)


def _read_meta(path: Path) -> RunMeta:
    """The ``meta.json`` of an earlier build (UsageError naming it if it is not one)."""
    try:
        return RunMeta.from_checked_json(read_json_dict(path, "meta"))
    except ValueError as exc:  # a scalar of the wrong kind, a key it does not know
        raise UsageError(f"meta {path}: {exc}; remove it to rebuild it") from None


def best_variant(root: Path, planned: SweepPlan) -> str:
    """Experiment 2's best variant by mean success among the finished runs (``bbrl`` if none): the one the
    sweep's video shows."""
    try:
        block = summarize_experiment2(planned.runs, n_resamples=100, base=root)
        return (block.best_variant_by_mean_success if block else None) or "bbrl"
    except UsageError:  # no run it can read yet
        return "bbrl"


class _Reporting:
    """The analysis a sweep runs (:class:`~.sweep.SweepAnalysis`): this module's :func:`best_variant` and
    :func:`build`."""

    def best_variant(self, root: Path, planned: SweepPlan) -> str:
        return best_variant(root, planned)

    def report(self, root: Path, planned: SweepPlan, *, wall_time: float, command: str,
               failed_jobs: Sequence[FailedJob]) -> BuiltReport:
        return build(root, wall_time=wall_time, command=command, failed_jobs=failed_jobs, planned=planned)


REPORTING = _Reporting()


def report_paths(root: Path) -> dict[str, str]:
    """Where a sweep's report and summary are."""

    return {"report": str(Path(root) / REPORT_HTML), "markdown": str(Path(root) / REPORT_MD),
            "summary": str(Path(root) / SUMMARY_JSON)}
