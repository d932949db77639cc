"""What several test files share: one environment for all tests, the CLI run in a child process or in this one
and the one-line refusal it must give, a folder's snapshot, a FIFO that never blocks a test, small real artifacts."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest

import introspect  # noqa: F401 -- imported to register the env (it sets MUJOCO_GL before mujoco loads)
from introspect import cli
from introspect.env.runner import EpisodeRunner, make_env


@pytest.fixture(scope="session")
def env():
    return make_env()


@pytest.fixture()
def runner(env):
    return EpisodeRunner(env, 0.0)


# ----------------------------------------------------------------------------- the CLI, and how it refuses
SRC = str(Path(__file__).resolve().parents[1] / "src")
CLI = [sys.executable, "-m", "introspect.cli"]
ROOT = os.geteuid() == 0


def run_cli(*args, timeout=600, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "PYTHONDONTWRITEBYTECODE": "1", **kw.pop("env", {})}
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, timeout=timeout, env=env,
                          **kw)


def main(*args) -> tuple[int, str]:
    """The CLI in this process (fast): exit status and stderr."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main([str(a) for a in args])
    return code, err.getvalue()


def cli_run(*args) -> tuple[int, str, str]:
    """The CLI in this process: exit status, stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = cli.main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def one_line(err: str, needle: str = "") -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert needle.lower() in lines[0].lower(), lines[0]
    return lines[0]


def refused(code_err, status: int = 2, needle: str = "") -> str:
    code, err = code_err if isinstance(code_err, tuple) else (code_err.returncode, code_err.stderr)
    assert code == status, err
    return one_line(err, needle)


# ----------------------------------------------------------------------------- what a folder holds, a FIFO
def snapshot(root: Path, ignore: tuple[str, ...] = ()) -> dict:
    """Every entry under ``root``: type, mode, size and content hash (files)."""
    out = {}
    for p in sorted([root, *root.rglob("*")]):
        if p.name in ignore:
            continue
        st_ = os.lstat(p)
        digest = hashlib.sha256(p.read_bytes()).hexdigest() if stat.S_ISREG(st_.st_mode) else None
        out[str(p.relative_to(root))] = (stat.S_IFMT(st_.st_mode), stat.S_IMODE(st_.st_mode), st_.st_size, digest)
    return out


@contextlib.contextmanager
def fifo(path: Path):
    """A FIFO at ``path``. Yields a list that is non-empty once anything opened the FIFO to read it (and so
    would wait on it for ever): the watcher then opens and closes it for writing, so that the reader gets
    an end of file and the test ends either way."""
    os.mkfifo(path)
    opened: list[bool] = []
    stop = threading.Event()

    def watch():
        while not stop.is_set():
            try:
                fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)  # ENXIO while no reader has it open
            except OSError:
                stop.wait(0.01)
                continue
            opened.append(True)
            os.close(fd)
            stop.wait(0.01)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    try:
        yield opened
    finally:
        stop.set()
        thread.join()


# ----------------------------------------------------------------------------- small real artifacts, a child
def _dataset(path: Path, seed: int, noise: float = 0.0, episodes: int = 60, rows: int = 40) -> None:
    rng = np.random.default_rng(seed)
    n = episodes * rows
    labels = np.tile(np.repeat([0, 1, 2], [15, 15, 10]), episodes)
    acts = (rng.normal(size=(n, 256)) + 2.0 * np.eye(3, 256)[labels]).astype(np.float32)
    meta = {"episodes": episodes, "noise": noise, "seed": 0, "point": "post", "driver": "expert", "success": 1.0}
    np.savez(path, activations=acts, labels=labels.astype(np.int64), episodes=np.repeat(np.arange(episodes), rows),
             steps=np.tile(np.arange(rows), episodes), meta=np.array(json.dumps(meta)))


@pytest.fixture(scope="session")
def art():
    """Small real artifacts in a folder everyone may read (some tests run as an unprivileged user)."""
    from introspect.choreographer.config import ChoreographerConfig
    from introspect.choreographer.jobs import run_choreographer
    from introspect.introspection.config import VAEConfig
    from introspect.introspection.jobs import train_vae_job

    d = Path(tempfile.mkdtemp(prefix="introspect-safety-"))
    os.chmod(d, 0o755)
    _dataset(d / "data.npz", 0)
    _dataset(d / "noisy.npz", 1, noise=0.05)  # another recording
    _dataset(d / "twin.npz", 2)  # the same recording settings, other rows
    train_vae_job(d / "data.npz", d / "vae.pt", VAEConfig(epochs=2, seed=0))
    run_choreographer(ChoreographerConfig("bbrl", episodes=12, eval_every=6, eval_episodes=1, seed=0), d / "run")
    for p in d.rglob("*"):
        os.chmod(p, 0o755 if p.is_dir() else 0o644)
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture()
def scratch():
    d = Path(tempfile.mkdtemp(prefix="introspect-scratch-"))
    os.chmod(d, 0o777)
    yield d
    shutil.rmtree(d, ignore_errors=True)


def copy_run(art: Path, dst: Path) -> Path:
    shutil.copytree(art / "run", dst)
    return dst


def _as_nobody():
    """In the child, before exec: root without the capabilities that bypass file permissions
    (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH), so a folder's mode bits hold as for any user."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):  # PR_CAPBSET_DROP: gone from the capabilities the exec'd program gets
        if libc.prctl(24, cap, 0, 0, 0) != 0:
            os._exit(98)


# ----------------------------------------------------------------------------- a job run in this process
class JobsHere:
    """The sweep's launcher, but the jobs ``here`` picks run in this process, where a test has broken what they
    call (a renderer, a network); the others go to the real launcher's workers."""

    def __init__(self, inner, here):
        self.inner, self.slots, self.pick, self.done = inner, inner.slots, here, []

    def submit(self, job, root):
        from introspect.experiments.sweep.execute import run_job

        if self.pick(job):
            self.done.append((job, run_job(job, root)))
        else:
            self.inner.submit(job, root)

    def wait_any(self):
        if self.done:
            out, self.done = self.done, []
            return out
        return self.inner.wait_any()

    def close(self):
        self.inner.close()

    def abort(self):
        self.inner.abort()


@pytest.fixture()
def jobs_here(monkeypatch):
    """``jobs_here(pick)``: the sweeps this test starts run the jobs ``pick`` chooses in this process."""
    from introspect.experiments.sweep import engine

    real = engine.make_launcher

    def install(pick):
        monkeypatch.setattr(engine, "make_launcher", lambda *a, **k: JobsHere(real(*a, **k), pick))

    return install
