"""reproduce: the smoke preset end to end, stage skipping, the Ray backend, locking; the job graph's
scheduling with a fake backend (simulated time, no training), job costs, the progress bar."""

import io
import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from introspect.errors import UsageError
from introspect.experiments import layout
from introspect.experiments.analysis import build
from introspect.experiments.jobs import SweepConfig, ending_line, reproduce
from introspect.experiments.layout import SweepLayout
from introspect.experiments.presets import PRESETS
from introspect.experiments.sweep import engine as sweep
from introspect.experiments.sweep import progress, schedule
from introspect.experiments.sweep.cost import JobCost
from introspect.experiments.sweep.execute import Fault, JobReturn, JobStatus, run_job
from introspect.experiments.sweep.plan import STEPS_PER_EPISODE, ChoreographerSpec, plan
from introspect.experiments.sweep.progress import SweepProgress
from introspect.locks import DirectoryLock
from introspect.machine import software

N_SMOKE_RUNS = sum(j.kind == "choreographer" for j in plan(PRESETS["smoke"]).jobs)
COST_FIELDS = {"kind", "status", "wall_seconds", "cpu_seconds", "env_steps", "physics_seconds", "expected_steps"}


@pytest.fixture(scope="module")
def smoke_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke") / "run"
    result = reproduce(SweepConfig("smoke", workers=2), out, progress=False)
    return out, result


def test_smoke_writes_report_summary_and_figures(smoke_dir):
    out, result = smoke_dir
    assert result.failed == []
    for f in ("report.html", "report.md", "summary.json"):
        assert (out / f).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["experiment2"]["variants"]) == set(PRESETS["smoke"].exp2_variants)
    assert summary["experiment3"] is not None
    assert len(list((out / "figures").glob("*.png"))) >= 5
    assert (out / "figures" / "video.gif").exists()
    exp4 = summary["experiment4"]  # three controllers at two noise levels, each task's tables
    assert len(exp4["records"]) == 6 and [t["tables"][0]["task"] for t in exp4["tables"]] == ["failure", "phase",
                                                                                              "noise"]
    assert "## Experiment 4 (ours, not in the paper)" in (out / "report.md").read_text()
    assert summary["software"] == software().to_json()  # the version and commit of the code that made it
    md = (out / "report.md").read_text()
    assert md.index("## ⚠ A wiring check, not a result") < md.index("## Run") < md.index("| git commit |")
    html = (out / "report.html").read_text()
    assert "data:image/png;base64" in html and 'src="http' not in html


def test_the_fe_headline_section_reads_a_sweeps_experiment_2(smoke_dir, tmp_path, monkeypatch):
    """scripts/fe_headline.py: one row per experiment-2 variant, BBRL's learned seeds as the summary says,
    and a second call replaces its section instead of adding one."""
    out, _ = smoke_dir
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))
    for name in ("fe_headline", "fe_study", "fe_draws"):
        sys.modules.pop(name, None)
    import fe_headline

    doc = tmp_path / "baseline.md"
    doc.write_text("# BBRL\n\nkept\n")
    monkeypatch.setattr(fe_headline, "DOC", doc)
    fe_headline.headline([out], "abc1234")
    fe_headline.headline([out], "abc1234")
    text = doc.read_text()
    assert text.startswith("# BBRL\n\nkept\n") and text.count(fe_headline.HEAD_START) == 1
    summary = json.loads((out / "summary.json").read_text())["experiment2"]
    rows = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("| variant")]
    assert [r.split(" | ")[0][2:] for r in rows] == list(summary["variants"])
    bbrl = summary["variants"]["bbrl"]["seed_outcomes"]
    assert f"BBRL learned in {bbrl['reached']} of {bbrl['n']} seeds" in text and "commit abc1234" in text
    assert "lineage env" not in text  # smoke plays Gymnasium's env; a lineage sweep's line says so


def test_a_sweep_over_two_fe_draws_clones_each_pools_them_and_reports_each(tmp_path):
    """fe_draws=2 on smoke: draw 1's behaviours are cloned with seed 1 under fe_1/, with their own VAE; its runs
    sit beside draw 0's; the summary pools both draws (twice the seeds) and holds each alone; the report shows
    the draws' table. A preset of one draw plans no fe_ path, and two draws of the shipped FE are refused."""
    out = tmp_path / "draws"
    config = SweepConfig("smoke", workers=2, overrides={"fe_draws": 2, "video": False, "exp3_seeds": 0})
    assert reproduce(config, out, progress=False).failed == []
    seeds = [json.loads((out / d / "behaviours/noise_0.00/config.json").read_text())["seed"] for d in ("", "fe_1")]
    assert seeds == [0, 1]
    weights = [(out / d / "behaviours/noise_0.00/behaviours.pt").read_bytes() for d in ("", "fe_1")]
    assert weights[0] != weights[1] and (out / "fe_1/introspection/noise_0.00/vae.pt").is_file()
    summary = json.loads((out / "summary.json").read_text())
    n = PRESETS["smoke"].exp2_seeds
    assert {g["n_seeds"] for g in summary["experiment2"]["variants"].values()} == {2 * n}
    by_draw = summary["experiment2_by_draw"]
    assert len(by_draw) == 2 and {g["n_seeds"] for b in by_draw for g in b["variants"].values()} == {n}
    assert by_draw[1]["variants"]["bbrl"]["run_dirs"] == [f"runs/exp2/noise_0.00/bbrl/fe_1-seed_{s}" for s in
                                                          range(n)]
    report = (out / "report.md").read_text()
    assert "Feature-network draws" in report and "all 2, pooled" in report and "1 (cloning seed 1)" in report
    for preset in PRESETS.values():
        assert not any("fe_" in job.key or "fe_" in job.output_dir for job in plan(preset).jobs)
    with pytest.raises(UsageError, match="fe_draws 2 needs train_behaviours"):
        PRESETS["quick"].with_overrides(fe_draws=2)


def test_the_plan_holds_each_groups_run_folders_pooled_and_by_draw():
    """What the analysis reads of a plan, made while planning: each group's run folders in plan order, every
    draw's pooled and each draw's alone (experiment 4's brief run is in no group), and draw 0's VAE of each
    noise level; a draw's job keys sit under fe_<d>/, draw 0's at the top."""
    planned = plan(PRESETS["smoke"].with_overrides(fe_draws=2))
    runs = [j.spec.run for j in planned.jobs if isinstance(j.spec, ChoreographerSpec) and j.spec.run is not None]
    for draw in (None, 0, 1):
        want: dict = {}
        for key in runs:
            if draw in (None, key.draw):
                want.setdefault(key.group, []).append(key.folder)
        got = planned.runs if draw is None else planned.runs_by_draw[draw]
        assert {group: list(folders) for group, folders in got.items()} == want
    assert planned.vaes == {0.0: "introspection/noise_0.00/vae.pt", 0.05: "introspection/noise_0.05/vae.pt"}
    assert {layout.vae_key(0.05, 1), layout.activations_key(0.05, 1)} <= {j.key for j in planned.jobs}


def test_second_run_skips_everything(smoke_dir):
    out, _ = smoke_dir
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("result.json")}
    assert len(stamps) == N_SMOKE_RUNS
    assert all(job.done(out) for job in plan(PRESETS["smoke"]).jobs)
    reproduce(SweepConfig("smoke", workers=1), out, progress=False)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("result.json")} == stamps


def test_smoke_costs_and_sweep_cost(smoke_dir):
    out, _ = smoke_dir
    for job in plan(PRESETS["smoke"]).jobs:
        cost = json.loads(SweepLayout(out).cost(job.key).read_text())
        assert COST_FIELDS <= set(cost) and cost["status"] == "done" and cost["wall_seconds"] > 0
        if job.kind in ("behaviours", "activations", "choreographer"):  # counted where MuJoCo steps
            assert cost["env_steps"] == job.expected_steps and cost["physics_seconds"] > 0
    sc = json.loads((out / "summary.json").read_text())["sweep_cost"]
    sessions = json.loads((out / "costs" / "sweep.json").read_text())["sessions"]
    assert sessions[0]["workers"] == 2 and sc["workers"] == sessions[-1]["workers"]  # later tests resume it
    assert 0 < sc["efficiency"] <= 1 and 0 < sc["physics_ratio"] < sc["efficiency"]
    assert set(sc) == {"workers", "wall_seconds", "busy_core_seconds", "efficiency", "physics_seconds",
                       "physics_ratio", "by_kind", "sessions"}
    assert set(sc["by_kind"]) == {"behaviours", "activations", "vae", "tsne", "choreographer", "video", "monitor",
                                  "predict"}
    assert sc["by_kind"]["choreographer"]["count"] == N_SMOKE_RUNS
    assert abs(sum(k["share"] for k in sc["by_kind"].values()) - 1) < 1e-3


def test_removed_run_is_redone_alone(smoke_dir):
    out, _ = smoke_dir
    run = out / "runs/exp2/noise_0.00/means/seed_0"
    before = (run / "train.csv").read_bytes()
    other = out / "runs/exp2/noise_0.00/bbrl/seed_0/result.json"
    stamp = other.stat().st_mtime_ns
    shutil.rmtree(run)  # files, and the TensorBoard folder when tensorboard is installed
    reproduce(SweepConfig("smoke", workers=1), out, progress=False)
    assert (run / "train.csv").read_bytes() == before  # deterministic
    assert other.stat().st_mtime_ns == stamp


def test_other_preset_in_same_dir_is_refused(smoke_dir):
    out, _ = smoke_dir
    with pytest.raises(UsageError, match="different preset"):
        reproduce(SweepConfig("quick", workers=1), out, progress=False)


@pytest.mark.parametrize("where, field, value, flag", [
    ("runs/exp2/noise_0.00/means/seed_0", "variant", "bbrl", "--variant"),  # another variant's run in its place
    ("runs/exp3/noise_0.05/bbrl/seed_0", "lr", 0.01, "--lr"),
    ("runs/exp3/noise_0.05/bbrl/seed_0", "seed", 5, "--seed"),
    ("runs/exp2/noise_0.00/bbrl/seed_0", "vae", "elsewhere/vae.pt", "--vae"),
])
def test_a_finished_run_is_used_only_if_it_is_the_planned_one(smoke_dir, tmp_path, where, field, value, flag):
    """Issue 26, defect 1: reproduce refuses a folder holding another run (naming it and the flag); report
    lists it as not usable, with the reason, and leaves it out of every statistic."""
    from introspect.experiments.jobs import report

    src, _ = smoke_dir
    out = tmp_path / "sweep"
    shutil.copytree(src, out)
    cfg_path = out / where / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg[field] = value
    cfg_path.write_text(json.dumps(cfg))
    with pytest.raises(UsageError, match=rf"{where}.*differs in {flag}"):
        reproduce(SweepConfig("smoke", workers=1), out, progress=False)
    report(out)
    failed = {f["run_dir"]: f["reason"] for f in json.loads((out / "summary.json").read_text())["failed"]}
    assert list(failed) == [where] and flag in failed[where]


def test_report_refuses_a_sweep_that_is_still_running(smoke_dir):
    """Issue 26: report on a sweep a reproduce holds would list its running runs as failed."""
    from introspect.experiments.jobs import report

    out, _ = smoke_dir
    summary = (out / "summary.json").read_bytes()
    with DirectoryLock(out):
        with pytest.raises(UsageError, match="a sweep is running in"):
            report(out)
    assert (out / "summary.json").read_bytes() == summary


def test_lock_refuses_a_second_holder(tmp_path):
    with DirectoryLock(tmp_path):
        with pytest.raises(UsageError, match="in use by pid"):
            with DirectoryLock(tmp_path):
                pass


def test_ray_backend_smoke(tmp_path):
    pytest.importorskip("ray")
    code = (
        "import json,sys; from introspect.experiments.jobs import SweepConfig, reproduce;"
        "r = reproduce(SweepConfig('smoke', workers=2, backend='ray',"
        " overrides={'exp3_seeds': 0, 'video': False}), sys.argv[1], progress=False);"
        "print(json.dumps(r.to_json()))"
    )
    out = tmp_path / "ray"
    r = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["failed"] == []
    assert len(list(out.rglob("result.json"))) == len(PRESETS["smoke"].exp2_variants) + 1  # experiment 4's brief run
    assert (out / "monitor/tables-phase/tables.json").exists()  # experiment 4's files came back from the workers
    assert (out / "report.html").exists()


# ----------------------------------------------------------------------------- the graph, with a fake backend
class FakeBackend(schedule.SimulatedLauncher):
    """Simulated time: a job takes ``expected_steps`` time units; its done-file appears when it ends."""

    def __init__(self, slots, kill_after=None):
        super().__init__(slots, lambda job: job.expected_steps)
        self.kill_after, self.submitted, self.root = kill_after, [], None

    def submit(self, job, root):
        assert len(self.heap) < self.slots
        assert all(job.needs)  # keys only
        self.submitted.append(job.key)
        super().submit(job, root)

    def wait_any(self):
        if self.kill_after is not None and sum(e[1] == "end" for e in self.events) >= self.kill_after:
            raise KeyboardInterrupt  # the sweep is killed
        return super().wait_any()

    def end(self, job, root):
        (self.root / job.done_file).parent.mkdir(parents=True, exist_ok=True)
        (self.root / job.done_file).write_text("{}")
        cost = JobCost(
            key=job.key, kind=job.kind, status=JobStatus.DONE, wall_seconds=1.0, cpu_seconds=1.0,
            env_steps=job.expected_steps, physics_seconds=0.5, expected_steps=job.expected_steps)
        return JobReturn(job.key, JobStatus.DONE, cost=cost)


class RecordedProgress(SweepProgress):
    """The sweep's progress, kept for the asserts (on a stream that is not a terminal: plain lines)."""

    last: "RecordedProgress"

    def __init__(self, jobs, done_before, stream=None):
        super().__init__(jobs, done_before, io.StringIO())
        RecordedProgress.last = self
        self.initial, self.most_running = self.steps, 0

    def started(self, job):
        super().started(job)
        self.most_running = max(self.most_running, sum(self.running.values()))


@pytest.fixture()
def fake(monkeypatch):
    """reproduce() with the fake backend: everything but the jobs and the report. Returns the backend."""
    monkeypatch.setattr(sweep, "SweepProgress", RecordedProgress)
    monkeypatch.setattr(build, "build", lambda root, **kw: {"failed": []})
    monkeypatch.setattr(sweep, "prepare_video", lambda root, planned, job, analysis: job)

    def run(out, workers=2, kill_after=None, **overrides):
        be = FakeBackend(workers, kill_after)
        be.root = Path(out)
        monkeypatch.setattr(sweep, "make_launcher", lambda backend, w, address=None: be)
        reproduce(SweepConfig("smoke", workers=workers, overrides=overrides), out, progress=True)
        return be

    return run


def _time(be, what, key):
    return next(t for t, w, k in be.events if w == what and k == key)


def test_episode_steps_constant_matches_the_runner():
    from introspect.env.runner import EPISODE_STEPS

    assert STEPS_PER_EPISODE == EPISODE_STEPS


def test_plan_graph_needs_and_expected_steps():
    preset = PRESETS["smoke"]
    jobs = {j.key: j for j in plan(preset).jobs}
    assert [k for k in jobs if k.startswith("behaviours/")] == ["behaviours/noise_0.00"]  # once, noise-free
    run = jobs["runs/exp2/noise_0.00/bbrl/seed_0"]
    assert run.needs == ("behaviours/noise_0.00",) and run.spec.vae is None
    assert run.expected_steps == (12 + 2 * 2) * 50  # 12 episodes, an evaluation of 2 every 6
    scaled = jobs["runs/exp2/noise_0.00/bbrl_scaled/seed_0"]  # reads the VAE file's statistics
    assert "vae/noise_0.00" in scaled.needs and scaled.spec.vae
    exp3 = jobs["runs/exp3/noise_0.05/means/seed_0"]
    assert exp3.needs == ("behaviours/noise_0.00", "vae/noise_0.05")
    assert exp3.spec.behaviours == "behaviours/noise_0.00/behaviours.pt"
    assert jobs["activations/noise_0.05"].needs == ("behaviours/noise_0.00",)
    assert jobs["activations/noise_0.05"].spec.config.driver in ("behaviours", "expert")
    assert jobs["behaviours/noise_0.00"].expected_steps == 12 * 50
    assert set(jobs["video"].needs) == {k for k in jobs if k.startswith("runs/exp2/")}
    assert (layout.activations_key(0.05), layout.vae_key(0.05)) == ("activations/noise_0.05", "vae/noise_0.05")
    assert (layout.activations_key(0.0, 1), layout.vae_key(0.0, 1)) == ("fe_1/activations/noise_0.00",
                                                                        "fe_1/vae/noise_0.00")
    assert all(n in jobs for j in jobs.values() for n in j.needs)


def test_bbrl_run_starts_before_any_vae_finishes(fake, tmp_path):
    # experiment 4 off: its tables' long chain behind the noise-0 VAE rightly goes first in a preset this small
    be = fake(tmp_path / "s", workers=2, train_behaviours=False, exp4_episodes=0)
    first_vae_end = min(t for t, w, k in be.events if w == "end" and k.startswith("vae/"))
    assert _time(be, "start", "runs/exp2/noise_0.00/bbrl/seed_0") < first_vae_end
    for t, w, k in be.events:  # and no job starts before what it needs has ended
        if w == "start":
            job = {j.key: j for j in plan(PRESETS["smoke"].with_overrides(train_behaviours=False,
                                                                           exp4_episodes=0)).jobs}[k]
            assert all(_time(be, "end", n) <= t for n in job.needs)


def test_longest_ready_job_first(fake, tmp_path):
    be = fake(tmp_path / "s", workers=1)
    jobs = {j.key: j for j in plan(PRESETS["smoke"]).jobs}
    rank = schedule.critical_path(list(jobs.values()))
    needed = {n for j in jobs.values() for n in j.needs}
    done: set[str] = set()
    for _t, what, key in be.events:  # with one worker: each start heads the longest chain among the ready jobs
        if what == "end":
            done.add(key)
            continue
        ready = [k for k, j in jobs.items() if k not in done and k not in be.submitted[:be.submitted.index(key)]
                 and all(n in done for n in j.needs)]
        assert rank[key] == max(rank[k] for k in ready), key
        leaves = [k for k in ready if k not in needed]  # nothing needs them: simply the longest first
        if key in leaves:
            assert jobs[key].expected_steps == max(jobs[k].expected_steps for k in leaves)
    assert be.submitted[0] == "behaviours/noise_0.00" and len(be.submitted) == len(jobs)
    # a chain is its own steps plus its longest dependant's: the noise-0 VAE leads to the video
    assert rank["vae/noise_0.00"] == jobs["vae/noise_0.00"].expected_steps + max(
        rank["tsne"], rank["runs/exp2/noise_0.00/means/seed_0"])
    assert rank["runs/exp3/noise_0.05/bbrl/seed_0"] == jobs["runs/exp3/noise_0.05/bbrl/seed_0"].expected_steps


def test_quick_preset_schedule_keeps_both_cores_busy(tmp_path):
    """Simulated with expected steps as durations: plain longest-first left one core idle for a late VAE."""
    be = FakeBackend(2)
    be.root = tmp_path
    jobs = plan(PRESETS["quick"]).jobs
    schedule.run_graph(jobs, tmp_path, be, prepare=lambda j: j)
    total, longest = sum(j.expected_steps for j in jobs), max(j.expected_steps for j in jobs)
    assert be.now - total / 2 < longest / 2  # the cores end less than half a job apart


def test_killed_sweep_resumes_without_redoing_finished_jobs(fake, tmp_path):
    out = tmp_path / "s"
    with pytest.raises(KeyboardInterrupt):
        fake(out, workers=2, kill_after=5)
    finished = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    be = fake(out, workers=2)
    jobs = plan(PRESETS["smoke"]).jobs
    redone = [k for k in be.submitted if next(j for j in jobs if j.key == k).done_file in finished]
    assert redone == [] and len(be.submitted) == len(jobs) - 5
    shown = RecordedProgress.last
    assert shown.initial == sum(j.expected_steps for j in jobs if j.done_file in finished)  # it starts there
    assert shown.steps == shown.total and (shown.done, shown.failed, sum(shown.running.values())) == (len(jobs), 0, 0)
    assert shown.line().startswith(f"sweep: {len(jobs)}/{len(jobs)} jobs, 0 failed, 100% of the env steps")
    sessions = json.loads((out / "costs" / "sweep.json").read_text())["sessions"]
    assert len(sessions) == 2 and all(s["workers"] == 2 for s in sessions)


def test_bar_total_is_env_steps(fake, tmp_path):
    fake(tmp_path / "s", workers=2)
    jobs = plan(PRESETS["smoke"]).jobs
    shown = RecordedProgress.last
    assert shown.total == sum(j.expected_steps for j in jobs) and shown.steps == shown.total
    assert shown.most_running == 2  # it counts the jobs under way, up to the workers


def test_progress_off_a_terminal_is_plain_lines_naming_the_stage(monkeypatch):
    """CI or a log file: whole lines now and then (never a \\r frame), each saying which stage is under way
    and how many of its jobs are done; the last line at the end."""
    monkeypatch.setattr(progress, "PLAIN_EVERY", 0.0)  # a line at every event
    jobs = plan(PRESETS["smoke"]).jobs
    runs = [j for j in jobs if j.kind.value == "choreographer"]
    out = io.StringIO()
    view = progress.SweepProgress(jobs, jobs[:1], out)
    view.started(runs[0])
    view.ended(runs[0], failed=True)
    view.close()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and len(lines) == 3
    assert lines[0].endswith(f"now training actor-critics 0/{len(runs)}")
    assert lines[1].startswith(f"sweep: 2/{len(jobs)} jobs, 1 failed,") and "now" not in lines[1]


def test_failed_upstream_job_skips_its_dependants_and_ends_with_usage_error(tmp_path):
    class Failing(FakeBackend):
        def wait_any(self):
            (job, returned), = super().wait_any()
            if job.key == "vae/noise_0.05":
                (self.root / "introspection/noise_0.05/vae.pt").unlink()
                returned = JobReturn(job.key, JobStatus.FAILED, Fault("ValueError", "broken"))
            return [(job, returned)]

    be = Failing(2)
    be.root = tmp_path
    jobs = plan(PRESETS["smoke"]).jobs
    results = schedule.run_graph(jobs, tmp_path, be)
    assert [r.key for r in results if r.failed] == ["vae/noise_0.05"]
    assert not [k for k in be.submitted if k.startswith("runs/exp3/") and "bbrl" not in k]  # they need that VAE
    assert "runs/exp3/noise_0.05/bbrl/seed_0" in be.submitted and "video" in be.submitted  # the others ran
    with pytest.raises(UsageError, match="job vae/noise_0.05 failed: ValueError: broken"):
        sweep._raise_fatal(jobs, results)


def test_execute_records_cost_of_a_real_run(tmp_path):
    job = next(j for j in plan(PRESETS["smoke"].with_overrides(train_behaviours=False, episodes=2, eval_every=2,
                                                              eval_episodes=1)).jobs
               if j.key == "runs/exp2/noise_0.00/bbrl/seed_0")
    returned = run_job(job, tmp_path)
    assert returned.status is JobStatus.DONE, returned
    cost = returned.cost.to_json()
    assert COST_FIELDS <= set(cost) and cost["env_steps"] == job.expected_steps == 150
    assert 0 < cost["physics_seconds"] < cost["wall_seconds"] and cost["cpu_seconds"] > 0


def test_reproduce_ends_with_a_sentence_and_keeps_its_json(smoke_dir):
    """The end of a sweep in words (wall time, jobs done and failed, where the report is); --json unchanged."""
    out, result = smoke_dir
    config = SweepConfig("smoke", workers=2)
    n = len(plan(PRESETS["smoke"]).jobs)
    line = ending_line(config, result)
    assert line.startswith("Finished in ") and "\n" not in line
    assert f"{n} of {n} jobs done, none failed." in line and f"The report is {out / 'report.html'} " in line
    assert "failures" not in line and "[]" not in line and "{}" not in line
    failed = replace(result, failed_jobs=["exp2/noise_0.00/means/seed_0"],
                     failures={"exp2/noise_0.00/means/seed_0": "RuntimeError: boom"})
    assert "1 failed (their faults are above and in the report)" in ending_line(config, failed)
    assert set(result.to_json()) == {"report", "markdown", "summary", "failed", "failures", "wall_seconds"}
