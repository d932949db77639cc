"""``reproduce --plan``: the job graph's size, expected steps and a projected wall time (nothing run)."""

import json
from dataclasses import asdict, replace

import pytest
from conftest import refused, run_cli

from introspect import cli
from introspect.errors import UsageError
from introspect.experiments import jobs as experiment_jobs
from introspect.experiments.bench.projection import (
    CALIBRATION_EPISODES,
    Rates,
    at_task_physics,
    duration_text,
    format_projection,
    job_seconds,
    project,
    rates_from_bench,
    remaining_seconds,
    simulate,
)
from introspect.experiments.bench.result import BenchResult, SweepFailure, SweepMeasure
from introspect.experiments.jobs import SweepConfig
from introspect.experiments.presets import PRESETS
from introspect.experiments.sweep.plan import STEPS_PER_EPISODE, Job, VAESpec, plan
from introspect.introspection.config import VAEConfig
from introspect.machine import Load

RATES = Rates(physics=1000.0, cloning=500.0, recording=800.0, training_bbrl=900.0, training_vae=600.0,
              evaluation=950.0, source="test")
# An `introspect bench --episodes 2 --process-episodes 3 --no-sweep --json` output written by the bench before
# its result was typed (BenchResult): the document its to_json keeps, and what `--rates FILE` users hold.
OLD_BENCH = json.loads("""{"behaviour_cloning": {"ratio_to_own_physics": 0.552, "ratio_to_physics": 0.34,
"steps_per_s": 356.7}, "choreographer_bbrl": {"ratio_to_own_physics": 0.707, "ratio_to_physics": 0.95,
"steps_per_s": 997.1}, "choreographer_means": {"ratio_to_own_physics": 0.758, "ratio_to_physics": 0.885,
"steps_per_s": 928.6}, "choreographer_means_fe": {"ratio_to_own_physics": 0.803, "ratio_to_physics": 0.722,
"steps_per_s": 757.4}, "choreographer_means_logvar": {"ratio_to_own_physics": 0.744, "ratio_to_physics": 1.025,
"steps_per_s": 1075.9}, "choreographer_sample": {"ratio_to_own_physics": 0.731, "ratio_to_physics": 1.072,
"steps_per_s": 1124.9}, "env_step": {"ratio_to_physics": 0.953, "steps_per_s": 999.9}, "episodes_per_measure": 2,
"evaluation_bbrl": {"ratio_to_own_physics": 0.816, "ratio_to_physics": 1.17, "steps_per_s": 1228.0},
"evaluation_means": {"ratio_to_own_physics": 0.841, "ratio_to_physics": 0.97, "steps_per_s": 1018.0},
"evaluation_means_fe": {"ratio_to_own_physics": 0.811, "ratio_to_physics": 0.598, "steps_per_s": 627.2},
"evaluation_means_logvar": {"ratio_to_own_physics": 0.807, "ratio_to_physics": 1.227, "steps_per_s": 1287.9},
"evaluation_sample": {"ratio_to_own_physics": 0.828, "ratio_to_physics": 1.113, "steps_per_s": 1168.2},
"physics_steps_per_s": 1049.2, "projection": {"paper": 11327.5, "quick": 2880.1, "smoke": 15.7, "workers": 2},
"recording": {"ratio_to_own_physics": 0.512, "ratio_to_physics": 0.564, "steps_per_s": 592.2}, "two_processes":
{"cores": 2, "one_process_steps_per_s": 456.6, "per_process": [673.4, 503.6], "speedup_vs_one": 1.423,
"steps_per_s": 649.5}, "whole_process_bbrl": {"episodes": 3, "episodes_run": 103, "physics_s": 3.99,
"ratio_to_own_physics": 0.376, "same_work": true, "wall_s": 10.59}}""")
OLD_SWEEP = {"preset": "smoke", "workers": 2, "wall_s": 80.1, "jobs_wall_s": 75.0, "busy_core_s": 140.2,
             "efficiency": 0.93, "physics_ratio": 0.41, "share_by_kind": {"choreographer": 0.8, "vae": 0.2},
             "failed": []}
OLD_SWEEP_FAILURE = {"preset": "smoke", "workers": 2, "error": "job behaviours failed: boom"}


def _bench_doc(rates: Rates) -> dict:
    """A whole bench document whose rows for the projection's kinds of work run at ``rates``."""
    doc = json.loads(json.dumps(OLD_BENCH))
    doc["physics_steps_per_s"] = rates.physics
    for key, rate in [("behaviour_cloning", rates.cloning), ("recording", rates.recording),
                      ("choreographer_bbrl", rates.training_bbrl), ("choreographer_means_logvar", rates.training_vae),
                      ("evaluation_means_logvar", rates.evaluation)]:
        doc[key]["steps_per_s"] = rate
    return doc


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
    runs = [j for j in plan(preset).jobs if j.kind == "choreographer"]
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
    assert p.jobs == len(plan(preset).jobs) and sum(k.jobs for k in p.by_kind.values()) == p.jobs
    assert p.by_kind["choreographer"].env_steps == sum(j.expected_steps for j in plan(preset).jobs
                                                       if j.kind == "choreographer")
    one = project(preset, 1, RATES)
    assert p.critical_path_seconds <= p.wall_seconds < one.wall_seconds  # two workers beat one, not the chain
    assert one.wall_seconds == pytest.approx(sum(k.core_seconds for k in one.by_kind.values()))
    faster = project(preset, 2, replace(RATES, training_bbrl=1800.0, training_vae=1200.0, evaluation=1900.0))
    assert faster.wall_seconds < p.wall_seconds


def test_rates_from_a_bench_output_and_clear_errors(tmp_path):
    good = _bench_doc(RATES)
    path = tmp_path / "bench.json"
    path.write_text(json.dumps(good))
    assert rates_from_bench(path) == replace(  # training and evaluation at the task's physics
        RATES, source=str(path),
        training_bbrl=at_task_physics(1000.0, 900.0, 900.0 / OLD_BENCH["choreographer_bbrl"]["ratio_to_own_physics"]),
        training_vae=at_task_physics(1000.0, 600.0,
                                     600.0 / OLD_BENCH["choreographer_means_logvar"]["ratio_to_own_physics"]),
        evaluation=at_task_physics(1000.0, 950.0, 950.0 / OLD_BENCH["evaluation_means_logvar"]["ratio_to_own_physics"]))
    for missing in ("recording", "choreographer_means_logvar"):
        path.write_text(json.dumps({k: v for k, v in good.items() if k != missing}))
        with pytest.raises(UsageError, match="not the output of"):
            rates_from_bench(path)
    path.write_text(json.dumps({**good, "surprise": 1}))
    with pytest.raises(UsageError, match="unknown field.*surprise"):
        rates_from_bench(path)
    path.write_text("[1, 2]")
    with pytest.raises(UsageError, match="not the output of"):
        rates_from_bench(path)
    with pytest.raises(UsageError, match="cannot read"):
        rates_from_bench(tmp_path / "missing.json")


@pytest.mark.parametrize("sweep, kind", [(None, type(None)), (OLD_SWEEP, SweepMeasure),
                                         (OLD_SWEEP_FAILURE, SweepFailure)])
def test_a_bench_document_reads_back_as_itself(sweep, kind):
    """The typed result writes the document the untyped bench wrote, key for key and value for value."""
    doc = {**OLD_BENCH, **({"sweep": sweep} if sweep else {})}
    result = BenchResult.from_json(doc)
    assert result.to_json() == doc and BenchResult.from_json(result.to_json()) == result
    assert result.training["means_logvar"].steps_per_s == 1075.9  # typed all the way down
    assert result.env_step.ratio_to_own_physics is None and result.projection.wall_seconds["smoke"] == 15.7
    assert result.whole_process_bbrl.same_work is True and result.two_processes.per_process == (673.4, 503.6)
    assert isinstance(result.sweep, kind)
    def task(key):  # training and evaluation at the expert's physics
        row = OLD_BENCH[key]
        return at_task_physics(1049.2, row["steps_per_s"], row["steps_per_s"] / row["ratio_to_own_physics"])

    assert Rates.from_bench(result, "x") == Rates(1049.2, 356.7, 592.2, task("choreographer_bbrl"),
                                                  task("choreographer_means_logvar"),
                                                  task("evaluation_means_logvar"), "x")
    older = {k: v for k, v in doc.items() if k not in ("projection", "whole_process_bbrl")}  # before bench projected
    assert BenchResult.from_json(older).to_json() == older


def test_cli_plan_reads_an_old_bench_file(tmp_path):
    """``--rates FILE`` accepts a bench file written before the result was typed, with or without a projection."""
    for name, doc in [("bench.json", {**OLD_BENCH, "sweep": OLD_SWEEP}),
                      ("older.json", {k: v for k, v in OLD_BENCH.items() if k != "projection"})]:
        (tmp_path / name).write_text(json.dumps(doc))
        r = run_cli("reproduce", "--preset", "smoke", "--plan", "--workers", "2", "--rates", tmp_path / name, "--json")
        assert r.returncode == 0, r.stderr
        rates = json.loads(r.stdout)["rates"]
        assert rates["source"].endswith(name)
        for key, kind in (("training_vae", "choreographer_means_logvar"), ("evaluation", "evaluation_means_logvar")):
            row = OLD_BENCH[kind]
            own = row["steps_per_s"] / row["ratio_to_own_physics"]
            assert rates[key] == pytest.approx(at_task_physics(1049.2, row["steps_per_s"], own))


def test_cli_plan_runs_nothing_and_writes_nothing(tmp_path):
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(_bench_doc(Rates(1000.0, *[700.0] * 5, "test"))))
    r = run_cli("reproduce", "--preset", "paper", "--plan", "--workers", "2", "--rates", bench, "--out",
                tmp_path / "sweep", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["jobs"] == len(plan(PRESETS["paper"]).jobs) and out["workers"] == 2 and out["wall_seconds"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench.json"]  # no sweep folder, no runs/
    refused(run_cli("reproduce", "--preset", "smoke", "--rates", bench, "--out", tmp_path / "x"), 2, "--plan")
    refused(run_cli("reproduce", "--plan", "--rates", tmp_path / "nope.json"), 2, "cannot read")


def test_a_preset_file_plans_its_own_sizes_and_a_bad_one_is_refused(tmp_path):
    """``--preset-file``: the user's preset (experiment 3 skipped, 4 seeds) plans exactly its jobs; a file with
    an unknown field or a bad value is one line and exit 2, and nothing is written."""
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(_bench_doc(Rates(1000.0, *[700.0] * 5, "test"))))
    mine = replace(PRESETS["smoke"], name="mine", exp2_seeds=4, exp3_seeds=0, exp4_episodes=0)
    (tmp_path / "mine.json").write_text(json.dumps(asdict(mine)))
    r = run_cli("reproduce", "--preset-file", tmp_path / "mine.json", "--plan", "--workers", "2", "--rates", bench,
                "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["preset"] == "mine" and out["jobs"] == len(plan(mine).jobs) != len(plan(PRESETS["smoke"]).jobs)
    assert out["by_kind"]["choreographer"]["jobs"] == 4 * len(mine.exp2_variants)
    (tmp_path / "bad.json").write_text(json.dumps({**asdict(mine), "exp2_seeds": 0}))
    (tmp_path / "odd.json").write_text(json.dumps({**asdict(mine), "colour": "red"}))
    refused(run_cli("reproduce", "--preset-file", tmp_path / "bad.json", "--plan", "--rates", bench), 2, "exp2_seeds")
    refused(run_cli("reproduce", "--preset-file", tmp_path / "odd.json", "--out", tmp_path / "s"), 2, "colour")
    refused(run_cli("reproduce", "--preset-file", tmp_path / "nope.json", "--out", tmp_path / "s"), 2, "nope.json")
    assert not (tmp_path / "s").exists() and not (tmp_path / "runs").exists()

def test_a_fresh_learners_rate_is_modelled_at_the_experts_physics():
    """Its overhead per step is kept; its cheap physics per step becomes the expert's."""
    assert at_task_physics(1000.0, 800.0, 1000.0) == pytest.approx(800.0)  # same physics: as measured
    # 1/800 s per step, of which 1/1600 physics: 0.625 ms overhead; at the expert's 1/1000 s physics: 1.625 ms
    assert at_task_physics(1000.0, 800.0, 1600.0) == pytest.approx(1 / 1.625e-3)
    assert at_task_physics(500.0, 800.0, 1600.0) < at_task_physics(1000.0, 800.0, 1600.0)


# ----------------------------------------------------------------------------- what reproduce says as it starts
@pytest.fixture()
def calibrated(monkeypatch):
    """The start line's calibration, replaced by fixed rates (counted: a refused sweep calibrates nothing)."""
    calls = []

    def measure(episodes):
        calls.append(episodes)
        return RATES

    monkeypatch.setattr(experiment_jobs, "measure_rates", measure)
    return calls


def test_reproduce_says_the_preset_its_jobs_and_the_plans_projection_before_it_starts(calibrated, tmp_path):
    line = experiment_jobs.starting_line(SweepConfig("quick", workers=2), tmp_path / "q")
    quick, smoke = project(PRESETS["quick"], 2, RATES), project(PRESETS["smoke"], 2, RATES)
    assert "\n" not in line and "the quick preset" in line and f"{quick.jobs} jobs on 2 workers" in line
    assert f"projected {duration_text(quick.wall_seconds)} here" in line  # --plan's projection, at the same rates
    assert f"--preset smoke, a wiring check, would take {duration_text(smoke.wall_seconds)}" in line
    assert calibrated == [CALIBRATION_EPISODES]
    line = experiment_jobs.starting_line(SweepConfig("smoke", workers=1), tmp_path / "s")
    assert f"the smoke preset into {tmp_path / 's'}: {smoke.jobs} jobs on 1 worker," in line
    assert "would take" not in line


@pytest.mark.parametrize(("average", "busy"), [(1.0, False), (1.9, False), (2.1, True), (8.0, True)])
def test_a_busy_machine_is_said_beside_the_projection(calibrated, monkeypatch, tmp_path, average, busy):
    """Other work on more than half of the cores (beyond the calibrating process): --plan and the start line
    say so, with the load, since the rates just measured are then lower than on quiet cores."""
    monkeypatch.setattr(experiment_jobs, "current_load", lambda: Load(average, 2))
    plan_text = format_projection(experiment_jobs.plan_sweep(SweepConfig("smoke", workers=2)))
    line = experiment_jobs.starting_line(SweepConfig("smoke", workers=2), tmp_path / "s")
    for text in (plan_text, line):
        assert ("the machine is busy" in text) is busy
        assert (f"load average {average:.1f} on 2 cores" in text) is busy


def test_a_resumed_sweep_is_projected_on_the_jobs_it_has_left():
    jobs = plan(PRESETS["smoke"]).jobs
    done = {j.key for j in jobs if j.kind.value in ("behaviours", "activations", "vae")}
    full, left = remaining_seconds(PRESETS["smoke"], 2, RATES, set()), remaining_seconds(PRESETS["smoke"], 2, RATES,
                                                                                          done)
    assert full == project(PRESETS["smoke"], 2, RATES).wall_seconds and 0 < left < full
    assert remaining_seconds(PRESETS["smoke"], 2, RATES, {j.key for j in jobs}) == 0


def test_a_sweep_refused_is_refused_before_its_start_line_or_a_calibration(calibrated, tmp_path):
    (tmp_path / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"])))
    with pytest.raises(UsageError, match="holds a run of a different preset"):
        experiment_jobs.starting_line(SweepConfig("quick", workers=2), tmp_path)
    (tmp_path / "f").write_text("a file\n")
    with pytest.raises(UsageError, match="not a folder"):
        experiment_jobs.starting_line(SweepConfig("smoke", workers=2), tmp_path / "f")
    assert calibrated == []


def test_a_bare_reproduce_prints_its_start_line_on_stderr_before_it_starts(calibrated, monkeypatch, tmp_path, capsys):
    """No preset given: the quick preset, said in one line before the sweep starts (here it is stopped at once)."""
    def stopped(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiment_jobs, "reproduce", stopped)
    assert cli.main(["reproduce", "--out", str(tmp_path / "q"), "--workers", "2"]) == 130
    out, err = capsys.readouterr()
    first, *rest = err.splitlines()
    assert out == "" and first.startswith(f"introspect reproduce: the quick preset into {tmp_path / 'q'}: ")
    assert "projected" in first and len(rest) == 1 and "interrupted" in rest[0]
    assert cli.main(["reproduce", "--out", str(tmp_path / "j"), "--workers", "2", "--json"]) == 130
    assert "introspect reproduce: the" not in capsys.readouterr().err  # --json: nothing but the JSON
