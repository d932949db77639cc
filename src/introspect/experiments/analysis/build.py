"""``introspect report DIR``: the statistics and the report of a sweep folder, from its finished runs."""

from __future__ import annotations

import os
import platform
from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from introspect.errors import MachineFault, UsageError
from introspect.experiments import layout
from introspect.experiments.analysis.meta import RunMeta
from introspect.experiments.analysis.report import REPORT_HTML, REPORT_MD, SUMMARY_JSON, build_report, write_summary
from introspect.experiments.analysis.report.figures import EXP4_FIGURE
from introspect.experiments.analysis.summarize import summarize_sweep
from introspect.experiments.analysis.summary import (
    Experiment4,
    MonitoredRecord,
    NoiseBlock,
    NoiseVaeHealth,
    SweepSummary,
)
from introspect.experiments.layout import SweepLayout
from introspect.experiments.presets import PRESET_FILE, Preset, preset_from_dict
from introspect.experiments.sweep.cost import sweep_cost
from introspect.experiments.sweep.engine import run_mismatch, unplanned_runs
from introspect.experiments.sweep.failures import FailedJob
from introspect.experiments.sweep.plan import Job, Monitored, MonitorSpec, PredictSpec, plan, runs_by_group
from introspect.fileio import atomic_write_json, check_writable_dir, os_fault
from introspect.introspection.io import vae_info
from introspect.introspection.records import TsneResult
from introspect.loading import read_json, read_json_dict
from introspect.machine import machine_info
from introspect.monitor.jobs import FIGURE_FILE, MonitorResult
from introspect.monitor.tasks import StateTables
from introspect.records import scalar_problem


def _vae_health_records(root: Path, preset: Preset) -> list[NoiseVaeHealth]:
    """Each noise level's VAE health, as its training recorded it, by noise (an unreadable record is left out)."""
    out = []
    for noise in sorted(set(preset.noise_levels())):
        try:
            info = vae_info(root / layout.vae_file(noise))
        except UsageError:
            continue
        if info is not None and info.health is not None:
            out.append(NoiseVaeHealth(noise, info.health))
    return out


def _tsne_result(where: SweepLayout) -> TsneResult | None:
    """Experiment 1's record, with its figure's path in the sweep folder; None before the t-SNE ran."""
    path = where / layout.TSNE_JSON
    if not path.exists():
        return None
    try:
        return TsneResult.from_json({**read_json_dict(path, "t-SNE result"), "png": layout.TSNE_PNG})
    except ValueError as exc:
        raise UsageError(f"{path} is not a t-SNE result: {exc}") from None


def _record(path: Path, what: str, cls: Any) -> Any:
    """A record file of the sweep's own (UsageError naming it if it is not one)."""
    try:
        return cls.from_json(read_json_dict(path, what))
    except (ValueError, TypeError) as exc:
        raise UsageError(f"{path} is not a {what}: {str(exc)[:200]}; remove its folder to make it again") from None


def _experiment4(where: SweepLayout, jobs: Sequence[Job]) -> Experiment4 | None:
    """Experiment 4's finished records and tables (None when none is finished). The report's figure: the
    trained controller's record at the highest noise level that shows a succeeding and a failing episode,
    else any record's that does."""
    records = [MonitoredRecord(j.spec.controller.value, j.spec.config.noise, j.output_dir,
                               _record(where / j.done_file, "monitor result", MonitorResult))
               for j in jobs if isinstance(j.spec, MonitorSpec) and j.done(where.root)]
    tables = [_record(where / j.done_file, "prediction tables", StateTables)
              for j in jobs if isinstance(j.spec, PredictSpec) and j.done(where.root)]
    if not records and not tables:
        return None
    both = [r for r in records if r.result.figure.succeeded is not None and r.result.figure.failed is not None]
    shown = sorted(both, key=lambda r: (r.controller == Monitored.TRAINED.value, r.noise))
    return Experiment4(records, tables, shown[-1].folder if shown else None)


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
          failed_jobs: Sequence[FailedJob] = (), jobs: Sequence[Job] | None = None) -> BuiltReport:
    """Statistics and report from the finished runs in ``root``. ``failed_jobs``: the jobs that failed as the
    sweep ran them (their faults go into the summary and the report); ``jobs``: the sweep's plan of
    ``preset`` (planned here when not given)."""

    root = Path(root)
    where = SweepLayout(root)
    preset = preset if preset is not None else _read_preset(root)
    extra = _extra_images(where)
    check_writable_dir(root, "run folder")
    check_writable_dir(root / layout.FIGURES_DIR, "figures folder")
    jobs = plan(preset) if jobs is None else jobs
    unusable = {job.output_dir: reason for job in jobs if (reason := run_mismatch(root, job))}
    summary = summarize_sweep(runs_by_group(jobs), base=root, unusable=unusable)
    try:
        cost = sweep_cost(root, [j.key for j in jobs])
    except (UsageError, MachineFault):  # an unreadable cost record: a record of time spent, not a result
        cost = None
    summary = replace(summary, unplanned_runs=unplanned_runs(root, jobs), experiment1=_tsne_result(where),
                      sweep_cost=cost, vae=_vae_health_records(root, preset) or None, machine=machine_info(),
                      failed_jobs=list(failed_jobs) or None,
                      experiment2_by_draw=_by_draw(root, preset, jobs, unusable) if preset.fe_draws > 1 else None,
                      experiment4=_experiment4(where, jobs))
    if summary.experiment4 is not None and summary.experiment4.figure is not None:
        extra[EXP4_FIGURE] = _own_file(where / summary.experiment4.figure / FIGURE_FILE)
    write_summary(root, summary)
    meta = _read_meta(where.meta) if where.meta.exists() else RunMeta()
    if cost is not None:  # every session's wall, an interrupted one's too (it never reached this step)
        meta = replace(meta, wall_time=cost.wall_seconds, sessions=cost.sessions)
    elif wall_time is not None:  # no cost record: the finished sessions' own walls
        meta = replace(meta, wall_time=round((meta.wall_time or 0.0) + wall_time, 1))
    if wall_time is not None:
        meta = replace(meta, command=command or meta.command or "")
    meta = replace(meta, preset=preset.name, machine=f"{platform.machine()}, {os.cpu_count()} cores, "
                   f"{platform.system()} {platform.release()}, Python {platform.python_version()}",
                   date=datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    atomic_write_json(where.meta, meta.to_json())
    build_report(root, summary, meta, extra)
    return BuiltReport(root, summary)


def _by_draw(root: Path, preset: Preset, jobs: Sequence[Job], unusable: dict[str, str]) -> list[NoiseBlock] | None:
    """Experiment 2 of each feature-network draw alone (None if a draw has no usable run yet)."""
    blocks = []
    for draw in range(preset.fe_draws):
        runs = {k: v for k, v in runs_by_group(jobs, draw).items() if k.exp == 2}
        block = summarize_sweep(runs, base=root, unusable=unusable).experiment2
        if block is None:
            return None
        blocks.append(block)
    return blocks


def _read_meta(path: Path) -> RunMeta:
    """The ``meta.json`` of an earlier build (UsageError naming it if it is not one)."""
    doc = read_json_dict(path, "meta")
    problem = scalar_problem(RunMeta, doc)
    if problem is None:
        try:
            return RunMeta.from_json(doc)
        except ValueError as exc:  # a key it does not know
            problem = str(exc)
    raise UsageError(f"meta {path}: {problem}; remove it to rebuild it")


def best_variant(root: Path, jobs: Sequence[Job]) -> str:
    """Experiment 2's best variant by mean success among the finished runs (``bbrl`` if none): the one the
    sweep's video shows."""
    try:
        runs = {k: v for k, v in runs_by_group(jobs).items() if k.exp == 2}
        block = summarize_sweep(runs, base=root, n_resamples=100).experiment2
        return (block.best_variant_by_mean_success if block else None) or "bbrl"
    except UsageError:  # no run it can read yet
        return "bbrl"


class _Reporting:
    """The analysis a sweep runs (:class:`~.sweep.SweepAnalysis`): this module's :func:`best_variant` and
    :func:`build`."""

    def best_variant(self, root: Path, jobs: Sequence[Job]) -> str:
        return best_variant(root, jobs)

    def report(self, root: Path, preset: Preset, jobs: Sequence[Job], *, wall_time: float, command: str,
               failed_jobs: Sequence[FailedJob]) -> BuiltReport:
        return build(root, preset, wall_time=wall_time, command=command, failed_jobs=failed_jobs, jobs=jobs)


REPORTING = _Reporting()


def report_paths(root: Path) -> dict[str, str]:
    """Where a sweep's report and summary are."""

    return {"report": str(Path(root) / REPORT_HTML), "markdown": str(Path(root) / REPORT_MD),
            "summary": str(Path(root) / SUMMARY_JSON)}
