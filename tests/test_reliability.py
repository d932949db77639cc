"""Kill it, feed it garbage: nothing lost, nothing half-written, nothing run."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from introspect.choreographer.config import ChoreographerConfig
from introspect.errors import UsageError

CLI = [sys.executable, "-m", "introspect.cli"]


def _train_cmd(out):
    return CLI + ["train-choreographer", "--out", str(out), "--variant", "bbrl", "--episodes", "40",
                  "--eval-every", "8", "--eval-episodes", "2", "--seed", "3", "--json"]


def test_sigkill_mid_run_then_resume_equals_uninterrupted(tmp_path):
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    assert subprocess.run(_train_cmd(ref), capture_output=True, timeout=600).returncode == 0
    proc = subprocess.Popen(_train_cmd(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not (killed / "checkpoint.pt").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # somewhere between two checkpoints
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (killed / "result.json").exists(), "the run finished before it could be killed"
    r = subprocess.run(_train_cmd(killed), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for f in ("train.csv", "eval.csv"):
        assert (ref / f).read_bytes() == (killed / f).read_bytes()
    assert not list(killed.glob(".*.tmp"))


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--variant", "nope"], "unknown variant"),
        (["--variant", "bbrl", "--episodes", "0"], "--episodes"),
        (["--variant", "bbrl", "--noise", "-0.1"], "noise"),
        (["--variant", "bbrl", "--episodes", "10", "--eval-every", "20"], "larger than"),
        (["--variant", "means"], "needs a trained VAE"),
        (["--variant", "bbrl", "--behaviours", "/nonexistent/dir"], "not found"),
        (["--variant", "means", "--vae", "/nonexistent.pt"], "not found"),
    ],
)
def test_bad_input_exits_2_one_line_writes_nothing(tmp_path, extra, needle):
    out = tmp_path / "o"
    r = subprocess.run(CLI + ["train-choreographer", "--out", str(out), *extra], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists()


def test_corrupt_vae_file_exits_2(tmp_path):
    bad = tmp_path / "vae.pt"
    bad.write_bytes(b"\x80\x04garbage")
    r = subprocess.run(CLI + ["train-choreographer", "--out", str(tmp_path / "o"), "--variant", "means", "--vae",
                              str(bad), "--episodes", "4", "--eval-every", "2"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "vae.pt" in r.stderr
    assert not (tmp_path / "o").exists()


def test_output_dir_of_another_run_is_refused(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "something.txt").write_text("precious")
    r = subprocess.run(CLI + ["train-choreographer", "--out", str(out), "--variant", "bbrl", "--episodes", "2",
                              "--eval-every", "2"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and (out / "something.txt").read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["something.txt"]


@settings(max_examples=60, deadline=None)
@given(
    episodes=st.integers(-5, 50), eval_every=st.integers(-5, 60), eval_episodes=st.integers(-3, 5),
    noise=st.one_of(st.floats(-1, 2), st.just(float("nan"))), variant=st.sampled_from(["bbrl", "means", "x", ""]),
)
def test_config_validation_property(episodes, eval_every, eval_episodes, noise, variant):
    cfg = ChoreographerConfig(variant=variant, episodes=episodes, eval_every=eval_every,
                              eval_episodes=eval_episodes, noise=noise)
    valid = (variant in ("bbrl", "means") and episodes > 0 and eval_every > 0 and eval_episodes > 0
             and eval_every <= episodes and 0.0 <= noise <= 1.0)
    if valid:
        cfg.validate()
    else:
        with pytest.raises(UsageError):
            cfg.validate()


def _reproduce_cmd(out, *extra):
    return CLI + ["reproduce", "--preset", "smoke", "--out", str(out), "--workers", "2", "--json", *extra]


def _csvs(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*.csv"))}


def test_sigkill_reproduce_then_resume_equals_uninterrupted(tmp_path):
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    assert subprocess.run(_reproduce_cmd(ref), capture_output=True, timeout=900).returncode == 0
    proc = subprocess.Popen(_reproduce_cmd(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 600
    while time.time() < deadline and not list(killed.glob("runs/**/result.json")):
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, mid-sweep
    proc.wait()
    assert not (killed / "report.html").exists()
    r = subprocess.run(_reproduce_cmd(killed), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    def numbers(path):  # the sweep's timings and the machine are a record of the session, not results
        return {k: v for k, v in json.loads(path.read_text()).items() if k not in ("sweep_cost", "machine")}

    assert numbers(ref / "summary.json") == numbers(killed / "summary.json")
    assert _csvs(ref) == _csvs(killed)
    # the report's wall time is both sessions', the killed one's too (it never reached the report step)
    sessions = json.loads((killed / "costs" / "sweep.json").read_text())["sessions"]
    meta = json.loads((killed / "meta.json").read_text())
    assert len(sessions) == meta["sessions"] == 2 and sessions[0]["wall_seconds"] > 0
    assert meta["wall_time"] == pytest.approx(sum(s["wall_seconds"] for s in sessions), abs=0.1)


def _poisoned(load):
    """``load_behaviours``, but the network reads NaN (fc1's first weight) as it trains, while its state dict,
    which names the behaviours to the check of the run's VAE, keeps the recorded weight: the run fails in
    training, as a diverging one does, not as a run given other behaviours."""
    import torch

    def poisoned(*args, **kwargs):
        net = load(*args, **kwargs)
        weight = net.fc1.weight
        recorded = weight.detach().clone()
        with torch.no_grad():
            weight[0, 0] = float("nan")
        net.register_state_dict_post_hook(lambda module, state, prefix, meta: state.__setitem__(
            prefix + "fc1.weight", recorded))
        return net

    return poisoned


def test_nan_in_one_run_fails_that_run_only(tmp_path, monkeypatch, jobs_here):
    from introspect.experiments import jobs
    from introspect.experiments.sweep import execute

    poisoned = "runs/exp2/noise_0.00/means/seed_0"
    jobs_here(lambda job: job.key == poisoned)  # that run in this process, with its network poisoned
    monkeypatch.setattr(execute, "load_behaviours", _poisoned(execute.load_behaviours))
    out = tmp_path / "nan"
    result = jobs.reproduce(jobs.SweepConfig(preset="smoke", workers=2), out, progress=False).to_json()
    assert any("means/seed_0" in f for f in result["failed"])
    failed = out / "runs/exp2/noise_0.00/means/seed_0/FAILED"
    assert failed.exists() and "non-finite" in failed.read_text()
    from introspect.experiments.presets import PRESETS

    smoke = PRESETS["smoke"]
    exp3_runs = len(smoke.exp3_variants) * smoke.exp3_seeds * len(smoke.exp3_noise)
    runs = len(smoke.exp2_variants) * smoke.exp2_seeds + exp3_runs
    assert len(list((out / "runs").rglob("result.json"))) == runs - 1  # every run but the poisoned one
    # experiment 4 monitors that run: its records are skipped, and the tables read the others
    assert not (out / "monitor/trained").exists() and (out / "monitor/brief/noise_0.00/monitor.json").exists()
    summary = __import__("json").loads((out / "summary.json").read_text())
    assert [f["variant"] for f in summary["failed"]] == ["means"]
    assert "FAILED" in (out / "report.md").read_text() or "failed" in (out / "report.md").read_text().lower()


def test_second_reproduce_on_same_dir_exits_2(tmp_path):
    from introspect.locks import DirectoryLock

    out = tmp_path / "locked"
    with DirectoryLock(out):
        r = subprocess.run(_reproduce_cmd(out), capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "in use by pid" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def _kill_when(path_glob_root, pattern, cmd):
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and not list(path_glob_root.glob(pattern)):
        time.sleep(0.05)
    time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def _state(path):
    import torch

    return torch.load(path, weights_only=True)


def test_sigkill_train_behaviours_resumes_identically(tmp_path):
    import torch

    def cmd(out):
        return CLI + ["train-behaviours", "--out", str(out), "--episodes", "12", "12", "12", "--checkpoint-every", "4",
                      "--json"]

    ref, killed = tmp_path / "ref", tmp_path / "killed"
    assert subprocess.run(cmd(ref), capture_output=True, timeout=600).returncode == 0
    _kill_when(killed, "checkpoint.pt", cmd(killed))
    assert not (killed / "behaviours.pt").exists()
    assert subprocess.run(cmd(killed), capture_output=True, timeout=600).returncode == 0
    assert (ref / "log.csv").read_bytes() == (killed / "log.csv").read_bytes()
    a, b = _state(ref / "behaviours.pt"), _state(killed / "behaviours.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_sigkill_train_vae_resumes_identically(tmp_path):
    import numpy as np
    import torch

    rng = np.random.default_rng(0)
    data = tmp_path / "acts.npz"
    np.savez(data, activations=rng.normal(size=(3000, 256)).astype(np.float32), labels=rng.integers(0, 3, 3000),
             episodes=np.repeat(np.arange(60), 50))

    def cmd(out):
        return CLI + ["train-vae", "--data", str(data), "--out", str(out), "--epochs", "30", "--json"]

    ref, killed = tmp_path / "ref.pt", tmp_path / "killed.pt"
    assert subprocess.run(cmd(ref), capture_output=True, timeout=600).returncode == 0
    _kill_when(tmp_path, "killed.ckpt", cmd(killed))
    assert not killed.exists()
    r = subprocess.run(cmd(killed), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert ref.with_suffix(".csv").read_bytes() == killed.with_suffix(".csv").read_bytes()
    a, b = _state(ref), _state(killed)
    assert all(torch.equal(a[k], b[k]) for k in a)
