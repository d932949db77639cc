"""A finished smoke sweep, copied and altered, read again: the report lists folders the preset does not
plan, fails a damaged experiment-4 record's job and reports the rest, and ``--plan --out`` projects what the
folder has left."""

from __future__ import annotations

import json
import shutil

import pytest

from introspect import cli
from introspect.errors import UsageError
from introspect.experiments import jobs as experiment_jobs
from introspect.experiments.bench.projection import Rates, format_projection
from introspect.experiments.jobs import SweepConfig, report, reproduce


@pytest.fixture(scope="module")
def smoke_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke") / "run"
    return out, reproduce(SweepConfig("smoke", workers=2), out, progress=False)


def test_report_lists_run_folders_the_preset_does_not_plan(smoke_dir, tmp_path):
    src, _ = smoke_dir
    out = tmp_path / "sweep"
    shutil.copytree(src, out)
    shutil.copytree(out / "runs/exp2/noise_0.00/means/seed_0", out / "runs/exp2/noise_0.00/means/seed_7")
    report(out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["unplanned_runs"] == ["runs/exp2/noise_0.00/means/seed_7"]
    assert summary["failed"] == [] and summary["experiment2"]["variants"]["means"]["n_seeds"] == 1
    assert "seed_7" in (out / "report.md").read_text()


def test_a_damaged_experiment_4_record_fails_its_job_and_the_rest_is_reported(smoke_dir, tmp_path, capsys):
    """``{}`` as a tables.json: that job is listed as failed, naming what the record lacks; the report is made."""
    src, _ = smoke_dir
    out = tmp_path / "sweep"
    shutil.copytree(src, out)
    damaged = sorted(out.glob("monitor/tables-*/tables.json"))
    assert damaged, "the smoke preset makes experiment 4's tables"
    damaged[0].write_text("{}")
    report(out)
    failed = json.loads((out / "summary.json").read_text())["failed_jobs"]
    assert [j["output"] for j in failed] == [str(damaged[0].parent.relative_to(out))]
    assert "no tables, records, folds" in failed[0]["message"] and "remove its folder" in failed[0]["message"]
    assert "Failed jobs (1)" in (out / "report.md").read_text()
    shutil.rmtree(out / "figures")
    (out / "figures").write_text("")
    assert cli.main(["report", str(out)]) == 2
    assert "figures is a file, not a folder" in capsys.readouterr().err


def test_plan_on_a_sweep_folder_projects_what_it_has_left(smoke_dir, tmp_path, monkeypatch):
    """``--plan --out DIR``: the whole sweep and what DIR's unfinished jobs need (0 on a finished sweep; one
    removed run, only it and what reads it). Nothing is written; another preset's folder is refused."""
    rates = Rates(physics=1000.0, cloning=500.0, recording=800.0, training_bbrl=900.0, training_vae=600.0,
                  evaluation=1200.0, source="test")
    monkeypatch.setattr(experiment_jobs, "measure_rates", lambda episodes: rates)
    src, _ = smoke_dir
    out = tmp_path / "sweep"
    shutil.copytree(src, out)
    config = SweepConfig("smoke", workers=2, plan=True)
    finished = experiment_jobs.plan_sweep(config, out)
    assert finished.jobs_done == finished.jobs and finished.remaining_seconds == 0 and finished.wall_seconds > 0
    assert f"{finished.jobs} of the {finished.jobs} jobs done" in format_projection(finished)
    shutil.rmtree(out / "runs/exp2/noise_0.00/means/seed_0")
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    left = experiment_jobs.plan_sweep(config, out)
    assert left.jobs_done < left.jobs and 0 < left.remaining_seconds < left.wall_seconds
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert experiment_jobs.plan_sweep(config, tmp_path / "absent").jobs_done is None
    with pytest.raises(UsageError, match="different preset"):
        experiment_jobs.plan_sweep(SweepConfig("quick", workers=2, plan=True), out)
