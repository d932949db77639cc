"""Experiment 4 in ``reproduce``: its jobs in the plan, the preset's sizes, the tables reading only the records
that were made, an unfinished record started over, and the report's sentences built from the tables' intervals."""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
from test_monitor import synthetic_record

from introspect.errors import UsageError
from introspect.experiments import layout
from introspect.experiments.analysis.report.blocks import Paragraph, Table
from introspect.experiments.analysis.report.experiment4 import compare, experiment4_items
from introspect.experiments.analysis.summary import Experiment4, MonitoredRecord
from introspect.experiments.presets import PRESET_FILE, PRESETS, Preset, preset_from_dict
from introspect.experiments.sweep import engine
from introspect.experiments.sweep.execute import JobStatus, run_job
from introspect.experiments.sweep.plan import (
    ChoreographerSpec,
    Job,
    JobKind,
    Monitored,
    MonitorSpec,
    PredictSpec,
    brief_episodes,
    plan,
)
from introspect.introspection.config import VAEConfig
from introspect.introspection.jobs import RecordingConfig, collect_activations, train_vae_job
from introspect.monitor.figure import FigureEpisodes
from introspect.monitor.jobs import SUMMARY_FILE, MonitorResult, read_monitor_output
from introspect.monitor.predict import AUROC, Score
from introspect.monitor.records import MonitorProvenance
from introspect.monitor.tasks import Cell, Pool, StateTables, TaskTable, phase_table

SMOKE = PRESETS["smoke"]


def test_the_plan_monitors_three_controllers_at_each_noise_level_then_makes_the_tables():
    planned = plan(SMOKE)
    jobs = {j.key: j for j in planned.jobs}
    monitors = [j for j in jobs.values() if isinstance(j.spec, MonitorSpec)]
    assert {(j.spec.controller, j.spec.config.noise) for j in monitors} == \
        {(c, n) for c in Monitored for n in SMOKE.noise_levels()}
    for j in monitors:  # each read by its own level's VAE, on a stream no training episode is on
        assert j.spec.vae == layout.vae_file(j.spec.config.noise) and j.spec.config.episodes == SMOKE.exp4_episodes
        assert layout.vae_key(j.spec.config.noise) in j.needs
    trained = next(j for j in monitors if j.spec.controller is Monitored.TRAINED)
    assert trained.spec.run == "runs/exp2/noise_0.00/means/seed_0" and trained.spec.run in trained.needs
    brief = jobs[layout.BRIEF_RUN]
    assert isinstance(brief.spec, ChoreographerSpec) and brief.spec.run is None
    assert brief.spec.config.episodes == SMOKE.eval_every and brief.spec.config.variant == "means"  # >= 1 interval
    assert brief_episodes(PRESETS["paper"]) == 200
    assert layout.BRIEF_RUN not in {r for runs in planned.runs.values() for r in runs}
    tables = [j for j in jobs.values() if isinstance(j.spec, PredictSpec)]
    assert {j.spec.config.task: j.spec.vae for j in tables} == \
        {"failure": None, "phase": None, "noise": layout.vae_file(0.0)}  # one VAE reads every level's records
    assert all(set(j.needs) == {m.key for m in monitors} for j in tables)
    assert {j.kind for j in monitors + tables} <= {k for k in JobKind if k.optional}


def test_no_experiment_4_and_one_without_a_vae_variant():
    assert not [j for j in plan(SMOKE.with_overrides(exp4_episodes=0)).jobs if j.key.startswith(layout.MONITOR_DIR)]
    one_level = plan(SMOKE.with_overrides(exp3_seeds=0, exp2_variants=("bbrl",))).jobs
    brief = next(j for j in one_level if j.key == layout.BRIEF_RUN)
    assert brief.spec.config.variant == "bbrl" and brief.spec.vae is None and "vae/noise_0.00" not in brief.needs
    assert not [j for j in one_level if isinstance(j.spec, PredictSpec) and j.spec.config.task == "noise"]


def test_a_preset_refuses_too_few_monitored_episodes_naming_the_field():
    with pytest.raises(UsageError, match="preset field exp4_episodes 3 is fewer than 10"):
        SMOKE.with_overrides(exp4_episodes=3)


def test_an_older_sweep_folder_is_one_without_experiment_4(tmp_path):
    """A preset.json written before experiment 4 existed: the sweep was made without it, so it resumes with
    experiment 4 off, and one with experiment 4 on is another sweep."""
    old = {k: v for k, v in json.loads(json.dumps(asdict(SMOKE))).items() if not k.startswith("exp4")}
    assert preset_from_dict(old, recorded=True).exp4_episodes == 0
    assert preset_from_dict(old).exp4_episodes == Preset().exp4_episodes  # a user's file: the defaults
    (tmp_path / PRESET_FILE).write_text(json.dumps(old))
    off = SMOKE.with_overrides(exp4_episodes=0)
    engine.check_sweep_folder(tmp_path, off, plan(off).jobs)
    with pytest.raises(UsageError, match="exp4_episodes 0 \\(this command: 10\\)"):
        engine.check_sweep_folder(tmp_path, SMOKE, plan(SMOKE).jobs)


def test_the_tables_read_only_the_records_that_were_made(tmp_path):
    jobs = plan(SMOKE).jobs
    tables = next(j for j in jobs if isinstance(j.spec, PredictSpec) and j.spec.config.task == "failure")
    assert engine.prepare_tables(tmp_path, jobs, tables) is None  # no record yet: skipped
    made = [j for j in jobs if isinstance(j.spec, MonitorSpec)][:2]
    for j in made:
        (tmp_path / j.done_file).parent.mkdir(parents=True)
        (tmp_path / j.done_file).write_text("{}")
    ready = engine.prepare_tables(tmp_path, jobs, tables)
    assert ready is not None and ready.spec.records == tuple(j.output_dir for j in made)
    assert ready.inputs == tuple(f"{j.output_dir}/monitor.npz" for j in made)


def _tables_of(root: Path, tables: Job, records: list[Job]) -> None:
    """The tables job's finished tables, as if made from ``records``."""
    read = [MonitorProvenance(controller=r.spec.label, variant="", behaviours="shipped", vae=r.spec.vae,
                              vae_sha256="0" * 64, noise=r.spec.config.noise, seed=0, episodes=10, stream=0)
            for r in records]
    out = root / tables.done_file
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(StateTables(tables=[], records=read, folds=5, seed=0, permuted=True,
                                          classifier="logistic", ci="t").to_json()))


def test_tables_made_while_a_record_was_missing_are_made_again_once_it_is(tmp_path):
    """A resumed sweep: a record failed before the tables ran; when it is made later, so are the tables."""
    jobs = plan(SMOKE).jobs
    tables = next(j for j in jobs if isinstance(j.spec, PredictSpec) and j.spec.config.task == "failure")
    monitors = [j for j in jobs if j.key in tables.spec.records]
    for j in monitors:
        (tmp_path / j.done_file).parent.mkdir(parents=True)
        (tmp_path / j.done_file).write_text("{}")
    _tables_of(tmp_path, tables, monitors[:-1])  # the last record had failed when they were made
    assert not engine.complete(tmp_path, jobs, tables)  # the sweep does not take them as finished
    ready = engine.prepare_tables(tmp_path, jobs, tables)  # the record exists now: they are made again
    assert ready is not None and ready.spec.records == tuple(j.output_dir for j in monitors)
    (tmp_path / monitors[-1].done_file).unlink()  # it failed again: the tables of the others stand
    assert engine.prepare_tables(tmp_path, jobs, tables) is None
    _tables_of(tmp_path, tables, monitors)
    assert engine.complete(tmp_path, jobs, tables)


@pytest.fixture(scope="module")
def shipped_sweep(tmp_path_factory):
    """A sweep folder with the noise-0 VAE of the shipped behaviours in its place."""
    root = tmp_path_factory.mktemp("sweep")
    vae = root / layout.vae_file(0.0)
    vae.parent.mkdir(parents=True)
    collect_activations(None, vae.parent / "acts.npz", RecordingConfig(episodes=6, seed=0))
    train_vae_job(vae.parent / "acts.npz", vae, VAEConfig(epochs=2, seed=0))
    return root


def test_an_unfinished_record_is_started_over(shipped_sweep):
    preset = SMOKE.with_overrides(train_behaviours=False)
    job = next(j for j in plan(preset).jobs if isinstance(j.spec, MonitorSpec) and j.spec.controller is Monitored.FIXED
               and j.spec.config.noise == 0.0)
    out = shipped_sweep / job.output_dir
    out.mkdir(parents=True)
    (out / "monitor.npz").write_bytes(b"cut short")  # a killed job's leftovers: no done file
    returned = run_job(job, shipped_sweep)
    assert returned.status is JobStatus.DONE, returned
    record = read_monitor_output(out)
    assert record.episodes == preset.exp4_episodes and record.provenance.controller == job.spec.label
    assert (out / SUMMARY_FILE).exists()


def _score(mean: float, half: float) -> Score:
    return Score(AUROC, mean, mean - half, mean + half, [mean] * 5, 0.5, None, 100, 20)


def _failure_table(noise: float, latent: Score, observation: Score) -> TaskTable:
    return TaskTable("failure", AUROC, "fixed order 0-1-2", noise, 20, 8,
                     ["observation (29)", "latent means (50)"], ["every step"],
                     [Cell("observation (29)", "every step", observation),
                      Cell("latent means (50)", "every step", latent)])


def test_the_report_compares_inputs_by_their_intervals():
    tables = [_failure_table(0.0, _score(0.9, 0.05), _score(0.6, 0.05)),  # higher
              _failure_table(0.05, _score(0.7, 0.1), _score(0.65, 0.1)),  # overlap
              _failure_table(0.1, _score(0.5, 0.02), _score(0.8, 0.02))]  # lower
    assert compare(tables, "every step", "latent means (50)", "observation (29)") == (
        "latent means (50) against observation (29): higher in 1 of 3 pool(s), lower in 1, the 95 % intervals "
        "overlap in 1")
    assert compare(tables, "every step", "latent means (50)", "activations (256)") == ""  # no pool scores both


def test_the_report_section_shows_success_and_the_tables():
    provenance = synthetic_record(0.0, 0).provenance
    result = MonitorResult(provenance=provenance, rows=180, success=0.6, failures=12, timeouts={},
                           figure=FigureEpisodes(0, 1, [0]), files=[])
    exp4 = Experiment4([MonitoredRecord("fixed", 0.0, "monitor/fixed/noise_0.00", result)],
                       [StateTables([_failure_table(0.0, _score(0.9, 0.05), _score(0.6, 0.05))], [provenance], 5, 0,
                                    True, "the classifier", "95% t-interval over the folds")])
    items = experiment4_items(exp4, [])
    success = next(b for b in items if isinstance(b, Table))
    assert success.rows == [["fixed", "0.600 (12 of 30 failed)"]]
    texts = [b.text for b in items if isinstance(b, Paragraph)]
    assert any(t.startswith("latent means (50) against observation (29): higher in 1 of 1") for t in texts)
    assert experiment4_items(None, []) == [Paragraph("Not run in this sweep.")]


def test_a_phase_the_records_never_leave_is_not_scored():
    record = synthetic_record(0.0, 0)
    one_phase = replace(record, phase=np.zeros_like(record.phase))
    table = phase_table(Pool([one_phase]), "fixed order", 0.0, 5, 0, False)
    assert table.cells == [] and table.note == "not scored: every row has the one label 0"


@pytest.mark.parametrize("name", ["fe-shipped", "fe-approach-10000"])
def test_a_committed_study_preset_resumes_its_published_sweep(name):
    """The study presets run experiment 2 only: each is the preset its published sweep folder recorded, so
    the documented command resumes that folder rather than refusing it."""
    repo = Path(__file__).resolve().parents[1]
    mine = preset_from_dict(json.loads((repo / f"scripts/presets/{name}.json").read_text()))
    recorded = preset_from_dict(json.loads((repo / f"docs/baseline/{name}/{PRESET_FILE}").read_text()), recorded=True)
    assert mine == recorded and mine.exp4_episodes == 0
