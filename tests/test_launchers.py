"""One conformance suite for every launcher (Hydra's ``launcher_common_tests`` pattern): an in-process
fake, the local process pool, and Ray on a real local Ray instance started here. Each runs real (tiny)
jobs: a run, a failure, a dependency whose file must reach the next job, an abort."""

import contextlib
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from introspect.choreographer.config import ChoreographerConfig
from introspect.experiments.layout import RunKey
from introspect.experiments.sweep.execute import JobStatus, run_job
from introspect.experiments.sweep.plan import ActivationsSpec, ChoreographerSpec, Job, VAESpec, choreographer_steps
from introspect.experiments.sweep.schedule import run_graph
from introspect.introspection.config import VAEConfig
from introspect.introspection.jobs import RecordingConfig
from introspect.rundir import RESULT_FILE


class InlineLauncher:
    """The fake: runs each job in this process when it is waited for."""

    def __init__(self, slots: int = 2):
        self.slots, self.pending = slots, []

    def submit(self, job, root):
        self.pending.append((job, Path(root)))

    def wait_any(self):
        job, root = self.pending.pop(0)
        return [(job, run_job(job, root))]

    def close(self):
        pass

    def abort(self):
        self.pending.clear()


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance for the module; at the end, every process it started (its agents included) must
    have ended within a few seconds of ``ray.shutdown()``."""
    import os

    from introspect.experiments.sweep.launchers import _watcher

    ray = pytest.importorskip("ray")
    before = _watcher.children_of(os.getpid())
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    roots = _watcher.children_of(os.getpid()) - before
    yield ray
    procs = _watcher.descendants(roots)
    ray.shutdown()
    deadline = time.time() + 15
    while _watcher.still_running(procs) and time.time() < deadline:
        time.sleep(0.2)
    left = _watcher.still_running(procs)
    names = []
    for pid in left:
        with contextlib.suppress(OSError):
            names.append(Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace"))
    _watcher.stop(left, grace=1.0)  # nothing leaks into the tests that follow
    assert not left, f"left running after ray.shutdown(): {names}"


@pytest.fixture(params=["inline", "local", "ray"])
def launcher(request):
    if request.param == "inline":
        made = InlineLauncher()
    elif request.param == "local":
        from introspect.experiments.sweep.launchers.local import LocalLauncher

        made = LocalLauncher(2)
    else:
        request.getfixturevalue("ray_instance")
        from introspect.experiments.sweep.launchers.ray import RayLauncher

        made = RayLauncher(None, 2)
    yield made
    made.close()


def _run(seed: int, episodes: int = 2) -> Job:
    key = RunKey(2, 0.0, "bbrl", seed)
    config = ChoreographerConfig(variant="bbrl", episodes=episodes, eval_every=episodes, eval_episodes=1, seed=seed)
    return Job(key.folder, ChoreographerSpec(key, config, None, None, key.folder), (), key.folder,
               f"{key.folder}/{RESULT_FILE}", (), choreographer_steps(config))


def _vae(data: str, needs=()) -> Job:
    return Job("vae", VAESpec(VAEConfig(epochs=2, seed=0), data, "introspection/vae.pt"), (data,), "introspection",
               "introspection/vae.pt", tuple(needs), 1)


def _wait_all(launcher, n: int) -> dict:
    returned = {}
    while len(returned) < n:
        for job, r in launcher.wait_any():
            assert r.key == job.key and job.key not in returned
            returned[job.key] = (job, r)
    return returned


def test_a_job_runs_writes_its_artifact_and_returns_its_cost(launcher, tmp_path):
    job = _run(0)
    launcher.submit(job, tmp_path)
    (done, r), = _wait_all(launcher, 1).values()
    assert r.status is JobStatus.DONE and r.fault is None and job.done(tmp_path)
    assert r.cost.env_steps == job.expected_steps == 150 and r.cost.physics_seconds > 0
    assert r.cost.kind == "choreographer" and r.cost.status == "done"


def test_a_failed_job_returns_its_fault_and_the_launcher_goes_on(launcher, tmp_path):
    bad = _vae("introspection/missing.npz")
    (tmp_path / "introspection").mkdir()
    (tmp_path / "introspection/missing.npz").write_bytes(b"not an npz file")  # shipped, unreadable
    launcher.submit(bad, tmp_path)
    (_, r), = _wait_all(launcher, 1).values()
    assert r.failed and r.fault is not None and not r.fault.machine
    assert r.fault.exception == "UsageError" and len(r.fault.error.splitlines()) == 1
    assert not bad.done(tmp_path)
    ok = _run(1)
    launcher.submit(ok, tmp_path)
    (_, r), = _wait_all(launcher, 1).values()
    assert r.status is JobStatus.DONE and ok.done(tmp_path)


def test_slots_jobs_at_once_each_returned_once(launcher, tmp_path):
    jobs = [_run(seed) for seed in range(launcher.slots)]
    for job in jobs:
        launcher.submit(job, tmp_path)
    returned = _wait_all(launcher, len(jobs))
    assert set(returned) == {j.key for j in jobs} and all(j.done(tmp_path) for j in jobs)


def test_a_dependency_s_output_reaches_the_job_that_needs_it(launcher, tmp_path):
    """Through the scheduler: the recording's file is written back here, then shipped to the VAE job."""
    data = "introspection/activations.npz"
    recording = Job("activations", ActivationsSpec(RecordingConfig(episodes=4, seed=0), None, data), (), data, data,
                    (), 4 * 50)
    returns = run_graph([recording, _vae(data, needs=("activations",))], tmp_path, launcher)
    assert [r.key for r in returns] == ["activations", "vae"] and not any(r.failed for r in returns)
    assert (tmp_path / "introspection/vae.pt").is_file() and (tmp_path / "introspection/vae.json").is_file()


def test_abort_stops_a_running_job_and_nothing_is_written_after(launcher, tmp_path):
    if isinstance(launcher, InlineLauncher):
        pytest.skip("the fake runs nothing until it is waited for")
    long = _run(0, episodes=2000)
    launcher.submit(long, tmp_path)
    # let it start: the local pool's run writes its folder at once; a Ray task writes into its own folder
    # (shipped back only at the end), so there the wait is the fallback's
    fallback = time.monotonic() + 5.0
    while not any(p.is_file() for p in tmp_path.rglob("*")) and time.monotonic() < fallback:
        time.sleep(0.1)
    launcher.abort()
    assert not long.done(tmp_path)
    stamp = sorted((p, p.stat().st_mtime_ns) for p in tmp_path.rglob("*") if p.is_file())
    time.sleep(2.0)
    assert sorted((p, p.stat().st_mtime_ns) for p in tmp_path.rglob("*") if p.is_file()) == stamp  # no writer left


def test_a_dead_worker_fails_its_job_as_the_machine_s_fault_and_the_pool_goes_on(tmp_path):
    """A worker killed under a job (as the kernel's OOM killer would): that job returns failed, the
    machine to blame, with one line; a new pool then runs the next job."""
    import multiprocessing
    import os
    import signal

    from introspect.experiments.sweep.launchers.local import LocalLauncher

    launcher = LocalLauncher(1)
    try:
        long = _run(0, episodes=2000)
        launcher.submit(long, tmp_path)
        deadline = time.monotonic() + 60.0
        while not (tmp_path / long.output_dir).is_dir() and time.monotonic() < deadline:
            time.sleep(0.1)  # the job has started in the worker
        for worker in multiprocessing.active_children():
            os.kill(worker.pid, signal.SIGKILL)
        (_, r), = _wait_all(launcher, 1).values()
        assert r.failed and r.fault.machine and not long.done(tmp_path)
        assert "worker process died" in r.fault.error and len(r.fault.error.splitlines()) == 1
        ok = _run(1)
        launcher.submit(ok, tmp_path)
        (_, r), = _wait_all(launcher, 1).values()
        assert r.status is JobStatus.DONE and ok.done(tmp_path)
    finally:
        launcher.close()


def test_a_sigterm_that_lands_in_a_weakref_callback_still_stops_the_job_quietly(tmp_path):
    """Python cannot raise from a weakref callback: it prints the exception and goes on. A worker's stop
    that lands there is sent again, so it unwinds the job after the callback, with no traceback."""
    script = tmp_path / "worker.py"
    script.write_text(textwrap.dedent("""
        import os, signal, weakref
        from introspect.experiments.sweep.launchers import local
        local._worker_init(os.getppid())
        local._IN_JOB = True  # as in a job

        class Thing:
            pass

        def callback(_):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10000):  # the handler runs here, inside the callback
                pass

        thing = Thing()
        ref = weakref.ref(thing, callback)
        try:
            del thing
            for _ in range(10 ** 7):
                pass
            print("went on")
        except local._StopWorker:
            print("stopped")
    """))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "stopped" and "Traceback" not in r.stderr, (r.stdout, r.stderr)
