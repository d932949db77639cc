"""Kill it, feed it garbage: nothing lost, nothing half-written, nothing run."""

import os
import signal
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from introspect.choreographer.train import ChoreographerConfig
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
