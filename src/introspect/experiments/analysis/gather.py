"""A sweep folder's whole summary, gathered from its plan: the statistics of the planned runs
(:mod:`.summarize`), the records the sweep's other jobs wrote (the t-SNE, each VAE's health, experiment 4),
what the sweep cost, and the machine."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from introspect.errors import MachineFault, UsageError
from introspect.experiments import layout
from introspect.experiments.analysis.summarize import summarize_draws, summarize_sweep
from introspect.experiments.analysis.summary import Experiment4, MonitoredRecord, NoiseVaeHealth, SweepSummary
from introspect.experiments.layout import SweepLayout
from introspect.experiments.sweep.cost import sweep_cost
from introspect.experiments.sweep.engine import run_mismatch, unplanned_runs
from introspect.experiments.sweep.failures import FailedJob
from introspect.experiments.sweep.plan import Job, Monitored, MonitorSpec, PredictSpec, SweepPlan
from introspect.introspection.io import vae_info, vae_info_path
from introspect.introspection.records import TsneResult
from introspect.loading import read_json_dict
from introspect.machine import machine_info, software
from introspect.monitor.jobs import MonitorResult
from introspect.monitor.tasks import StateTables


def gather_summary(root: Path, planned: SweepPlan, failed_jobs: Sequence[FailedJob] = ()) -> SweepSummary:
    """The summary of the sweep folder ``root`` of the plan ``planned``, from what is finished there;
    ``failed_jobs``: the jobs that failed as the sweep ran them."""
    where = SweepLayout(root)
    unusable = {job.output_dir: reason for job in planned.jobs if (reason := run_mismatch(root, job))}
    summary = summarize_sweep(planned.runs, base=root, unusable=unusable)
    by_draw = summarize_draws(planned.runs_by_draw, base=root, unusable=unusable)
    try:
        cost = sweep_cost(root, [j.key for j in planned.jobs])
    except (UsageError, MachineFault):  # an unreadable cost record: a record of time spent, not a result
        cost = None
    experiment4, unreadable = _experiment4(where, planned.jobs)
    return replace(summary, unplanned_runs=unplanned_runs(root, planned.jobs), experiment1=_tsne_result(where),
                   sweep_cost=cost, vae=_vae_health_records(root, planned.vaes) or None, machine=machine_info(),
                   failed_jobs=[*failed_jobs, *unreadable] or None, experiment2_by_draw=by_draw,
                   experiment4=experiment4, software=software())


def _vae_health_records(root: Path, vaes: Mapping[float, str]) -> list[NoiseVaeHealth]:
    """Each noise level's VAE health, as its training recorded it, by noise; a record that cannot be read, or
    whose numbers no VAE has, is kept with its problem (the report shows it, and marks what reads that VAE)."""
    out = []
    for noise, vae in vaes.items():
        try:
            info = vae_info(root / vae)
        except UsageError as exc:
            out.append(NoiseVaeHealth(noise, None, str(exc)))
            continue
        if info is None or info.health is None:
            continue
        problem = info.health.problem()
        out.append(NoiseVaeHealth(noise, None, f"{vae_info_path(root / vae)}: {problem}") if problem
                   else NoiseVaeHealth(noise, info.health))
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
        raise UsageError(f"{path} is not a {what} ({str(exc)[:200]}); remove its folder to make it again") from None


def _experiment4(where: SweepLayout, jobs: Sequence[Job]) -> tuple[Experiment4 | None, list[FailedJob]]:
    """Experiment 4's finished records and tables (None when none is finished), and a failed job for each
    finished one whose record cannot be read (the rest of the report is still made). The report's figure: the
    trained controller's record at the highest noise level that shows a succeeding and a failing episode,
    else any record's that does."""
    records, tables, unreadable = [], [], []
    for j in jobs:
        if not isinstance(j.spec, (MonitorSpec, PredictSpec)) or not j.done(where.root):
            continue
        try:
            if isinstance(j.spec, MonitorSpec):
                records.append(MonitoredRecord(j.spec.controller.value, j.spec.config.noise, j.output_dir,
                                               _record(where / j.done_file, "monitor result", MonitorResult)))
            else:
                tables.append(_record(where / j.done_file, "prediction tables", StateTables))
        except UsageError as exc:
            unreadable.append(FailedJob(j.key, j.kind.value, j.output_dir, type(exc).__name__, str(exc)))
    if not records and not tables:
        return None, unreadable
    both = [r for r in records if r.result.figure.succeeded is not None and r.result.figure.failed is not None]
    shown = sorted(both, key=lambda r: (r.controller == Monitored.TRAINED.value, r.noise))
    return Experiment4(records, tables, shown[-1].folder if shown else None), unreadable
