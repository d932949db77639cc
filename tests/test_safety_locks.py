"""One process per run folder: a command on a run another process holds is refused (exit 2, one line), two at
once end with one whole run, and a run finished while this process waited for the lock is not redone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

from conftest import CLI, SRC, refused, run_cli

from introspect.locks import DirectoryLock


def test_second_train_choreographer_on_a_held_run_is_refused(scratch):
    out = scratch / "run"
    with DirectoryLock(out):
        r = run_cli("train-choreographer", "--out", out, "--variant", "bbrl", "--episodes", "4", "--eval-every", "2",
                    "--json")
    refused(r, 2, "in use by pid")
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_two_train_choreographer_at_once_end_with_one_whole_run(scratch):
    out = scratch / "run"
    cmd = ["train-choreographer", "--out", out, "--variant", "bbrl", "--episodes", "60", "--eval-every", "10",
           "--eval-episodes", "2", "--json"]
    env = {**os.environ, "PYTHONPATH": SRC, "PYTHONDONTWRITEBYTECODE": "1"}
    first = subprocess.Popen(CLI + [str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.time() + 300
    while time.time() < deadline and not (out / "checkpoint.pt").exists():
        time.sleep(0.05)
    # Paused while the second starts, so a fast host cannot finish the first run before it.
    first.send_signal(signal.SIGSTOP)
    try:
        second = run_cli(*cmd)
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(600) == 0
    refused(second, 2, "in use by pid")
    train = (out / "train.csv").read_text().splitlines()
    evals = (out / "eval.csv").read_text().splitlines()
    assert len(train) == 61 and len(evals) == 7
    assert json.loads((out / "result.json").read_text())["episodes"] == 60
    again = run_cli(*cmd)
    assert again.returncode == 0 and (out / "train.csv").read_text().splitlines() == train


def test_run_finished_by_another_process_while_this_one_waited_is_not_redone(scratch, monkeypatch):
    """A process stopped (SIGSTOP) while it waits for the lock, another finishing the run meanwhile: the state is
    read again under the lock."""
    from introspect import rundir as lock_mod  # where run folders take their lock
    from introspect.behaviours.io import load_behaviours
    from introspect.choreographer.config import ChoreographerConfig
    from introspect.choreographer.train import train_choreographer

    net = load_behaviours()
    cfg = ChoreographerConfig(variant="bbrl", episodes=6, eval_every=3, eval_episodes=1)
    out = scratch / "run"
    real_lock = lock_mod.DirectoryLock

    def stamp():
        return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.iterdir() if p.is_file()
                and p.name != ".lock"}

    stamps = []

    class LateLock(real_lock):  # the other process ran the whole run while this one was paused
        def __enter__(self):
            monkeypatch.setattr(lock_mod, "DirectoryLock", real_lock)
            train_choreographer(cfg, out, net, progress=False, tensorboard=False)
            stamps.append(stamp())
            return super().__enter__()

    monkeypatch.setattr(lock_mod, "DirectoryLock", LateLock)
    result = train_choreographer(cfg, out, net, progress=False, tensorboard=False)
    assert stamps and stamp() == stamps[0]  # nothing redone, nothing rewritten
    assert result.episodes == 6 and len((out / "train.csv").read_text().splitlines()) == 7
