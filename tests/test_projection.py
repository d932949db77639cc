"""``reproduce --plan``: the job graph's size, expected steps and a projected wall time (nothing run)."""

import json
from dataclasses import replace

import pytest

from introspect.errors import UsageError
from introspect.experiments.plan import STEPS_PER_EPISODE, Job, VAESpec, plan
from introspect.introspection.vae import VAEConfig
from introspect.experiments.presets import PRESETS
from introspect.experiments.projection import Rates, job_seconds, project, rates_from_bench, simulate
from tests.test_safety import refused, run_cli

RATES = Rates(physics=1000.0, cloning=500.0, recording=800.0, training_bbrl=900.0, training_vae=600.0,
              evaluation=950.0, source="test")


def _job(key, needs=(), steps=1):
    return Job(key, VAESpec(VAEConfig(), "data.npz", "vae.pt"), needs=tuple(needs), expected_steps=steps)


def test_simulation_follows_the_sweeps_scheduler():
    """a -> (b, c), d alone. Two workers: a and d start; the longest chain (a, then b) goes first."""
    jobs = [_job("a", steps=10), _job("b", ["a"], 5), _job("c", ["a"], 1), _job("d", steps=4)]
    seconds = {"a": 10.0, "b": 5.0, "c": 1.0, "d": 4.0}
    assert simulate(jobs, seconds, 1) == 20.0  # one worker: the sum
    assert simulate(jobs, seconds, 2) == 15.0  # a | d; at 10 b and c; b ends at 15
    assert simulate(jobs, seconds, 10) == 15.0  # the longest chain bounds it


def test_a_choreographer_job_is_its_training_plus_its_evaluations_at_their_rates():
    preset = PRESETS["smoke"]
    runs = [j for j in plan(preset) if j.kind == "choreographer"]
    cfg = runs[0].spec.config
    evaluations = -(-cfg.episodes // cfg.eval_every)  # every eval_every episodes and after the last
    train, evaluation = cfg.episodes * STEPS_PER_EPISODE, evaluations * cfg.eval_episodes * STEPS_PER_EPISODE
    bbrl = next(j for j in runs if j.spec.config.variant == "bbrl")
    means = next(j for j in runs if j.spec.config.variant == "means")
    start = job_seconds(bbrl, RATES) - train / 900.0 - evaluation / 950.0
    assert start == pytest.approx(job_seconds(means, RATES) - train / 600.0 - evaluation / 950.0) and start > 0


def test_projection_of_a_preset_counts_every_job_and_scales_with_the_rates():
    preset = PRESETS["quick"]
    p = project(preset, 2, RATES)
    assert p.jobs == len(plan(preset)) and sum(k.jobs for k in p.by_kind.values()) == p.jobs
    assert p.by_kind["choreographer"].env_steps == sum(j.expected_steps for j in plan(preset)
                                                       if j.kind == "choreographer")
    one = project(preset, 1, RATES)
    assert p.critical_path_seconds <= p.wall_seconds < one.wall_seconds  # two workers beat one, not the chain
    assert one.wall_seconds == pytest.approx(sum(k.core_seconds for k in one.by_kind.values()))
    faster = project(preset, 2, replace(RATES, training_bbrl=1800.0, training_vae=1200.0, evaluation=1900.0))
    assert faster.wall_seconds < p.wall_seconds


def test_rates_from_a_bench_output_and_clear_errors(tmp_path):
    good = {"physics_steps_per_s": 1000.0, **{k: {"steps_per_s": v} for k, v in [
        ("behaviour_cloning", 500.0), ("recording", 800.0), ("choreographer_bbrl", 900.0),
        ("choreographer_means_logvar", 600.0), ("evaluation_means_logvar", 950.0)]}}
    path = tmp_path / "bench.json"
    path.write_text(json.dumps(good))
    assert rates_from_bench(path) == replace(RATES, source=str(path))
    del good["recording"]
    path.write_text(json.dumps(good))
    with pytest.raises(UsageError, match="not the output of"):
        rates_from_bench(path)
    with pytest.raises(UsageError, match="cannot read"):
        rates_from_bench(tmp_path / "missing.json")


def test_cli_plan_runs_nothing_and_writes_nothing(tmp_path):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps({"physics_steps_per_s": 1000.0, **{k: {"steps_per_s": 700.0} for k in [
        "behaviour_cloning", "recording", "choreographer_bbrl", "choreographer_means_logvar",
        "evaluation_means_logvar"]}}))
    r = run_cli("reproduce", "--preset", "paper", "--plan", "--workers", "2", "--rates", bench, "--out",
                tmp_path / "sweep", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["jobs"] == len(plan(PRESETS["paper"])) and out["workers"] == 2 and out["wall_seconds"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench.json"]  # no sweep folder, no runs/
    refused(run_cli("reproduce", "--preset", "smoke", "--rates", bench, "--out", tmp_path / "x"), 2, "--plan")
    refused(run_cli("reproduce", "--plan", "--rates", tmp_path / "nope.json"), 2, "cannot read")
