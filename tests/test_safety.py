"""Issue 17: nothing lost, nothing silently wrong. Every reproduction of the issue fails loudly and
cleanly: exit 2 (bad input) or 1 (the machine), one line on stderr, nothing overwritten or lost."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from introspect import cli
from introspect.errors import MachineFault, UsageError
from introspect.fileio import atomic_write_bytes, claim_outputs
from introspect.locks import DirectoryLock

SRC = str(Path(__file__).resolve().parents[1] / "src")
CLI = [sys.executable, "-m", "introspect.cli"]
ROOT = os.geteuid() == 0


# ----------------------------------------------------------------------------- helpers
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


def _dataset(path: Path, seed: int, noise: float = 0.0, episodes: int = 60, rows: int = 40) -> None:
    rng = np.random.default_rng(seed)
    n = episodes * rows
    labels = np.tile(np.repeat([0, 1, 2], [15, 15, 10]), episodes)
    acts = (rng.normal(size=(n, 256)) + 2.0 * np.eye(3, 256)[labels]).astype(np.float32)
    meta = {"episodes": episodes, "noise": noise, "seed": 0, "point": "post", "driver": "expert", "success": 1.0}
    np.savez(path, activations=acts, labels=labels.astype(np.int64), episodes=np.repeat(np.arange(episodes), rows),
             steps=np.tile(np.arange(rows), episodes), meta=np.array(json.dumps(meta)))


@pytest.fixture(scope="module")
def art():
    """Small real artifacts in a folder everyone may read (some tests run as an unprivileged user)."""
    from introspect.choreographer.config import ChoreographerConfig
    from introspect.choreographer.jobs import run_choreographer
    from introspect.introspection.jobs import train_vae_job
    from introspect.introspection.vae import VAEConfig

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


# ----------------------------------------------------------------------------- 1. tsne over its inputs
def test_tsne_out_naming_its_dataset_is_refused(art, scratch):
    shutil.copy(art / "data.npz", scratch / "D.npz")
    shutil.copy(art / "vae.pt", scratch / "V.pt")
    shutil.copy(art / "vae.json", scratch / "V.json")
    before = snapshot(scratch)
    refused(main("tsne", "--data", scratch / "D.npz", "--vae", scratch / "V.pt", "--out", scratch / "D.npz"),
            2, ".png")
    refused(main("tsne", "--data", scratch / "D.npz", "--vae", scratch / "V.pt", "--out", scratch / "V.png"),
            2, "info file")  # V.png's scores would be V.json, the VAE's own info file
    assert snapshot(scratch) == before


def test_tsne_replaces_only_a_png(art, scratch):
    """A dataset copied to fake.png is not an image: tsne --out fake.png refuses it (issue 26, defect 3)."""
    shutil.copy(art / "data.npz", scratch / "fake.png")
    before = snapshot(scratch)
    refused(main("tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", scratch / "fake.png"),
            2, "not a PNG")
    assert snapshot(scratch) == before
    out = scratch / "t.png"  # a previous t-SNE figure is replaced
    assert main("tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", out, "--max-points", "50")[0] == 0
    assert main("tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", out, "--max-points", "60")[0] == 0


def test_writer_refuses_what_is_not_a_regular_file(scratch):
    os.mkfifo(scratch / "fifo.png")
    (scratch / "dir.png").mkdir()
    os.symlink(scratch / "elsewhere", scratch / "link.png")
    if ROOT:  # a device node, as in the issue (/dev/null would be replaced by a regular file)
        os.mknod(scratch / "null.png", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    before = snapshot(scratch)
    for name in ("fifo.png", "dir.png", "link.png") + (("null.png",) if ROOT else ()):
        with pytest.raises(UsageError, match="not a regular file"):
            atomic_write_bytes(scratch / name, b"png")
        with pytest.raises(UsageError):
            claim_outputs({"figure": scratch / name})
    assert snapshot(scratch) == before


def test_tsne_out_device_or_folder_refused_before_work(art, scratch):
    (scratch / "x.png").mkdir()
    args = ["tsne", "--data", art / "data.npz", "--vae", art / "vae.pt"]
    refused(main(*args, "--out", scratch / "x.png"), 2, "folder")
    refused(main(*args, "--out", "/dev/null"), 2)
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    (scratch / "y.json").write_text('{"precious": true}\n')  # not a t-SNE result: never replaced
    refused(main(*args, "--out", scratch / "y.png"), 2, "not a t-SNE result")
    assert json.loads((scratch / "y.json").read_text()) == {"precious": True}


# ----------------------------------------------------------------------------- 2. train-vae's names
@pytest.mark.parametrize("name", ["foo.ckpt", "bar.json", "foo.csv", "baz.FAILED"])
def test_train_vae_out_colliding_with_its_own_files_is_refused(art, scratch, name):
    refused(main("train-vae", "--data", art / "data.npz", "--out", scratch / name, "--epochs", "1"), 2,
            "would both be")
    assert list(scratch.iterdir()) == []


def test_train_vae_does_not_replace_files_of_another_artifact(art, scratch):
    (scratch / "results.csv").write_text("a,b\n1,2\n")
    (scratch / "results.json").write_text("{}\n")
    before = snapshot(scratch)
    refused(main("train-vae", "--data", art / "data.npz", "--out", scratch / "results.pt", "--epochs", "1"), 2,
            "belongs to no VAE run")
    assert snapshot(scratch) == before
    refused(main("train-vae", "--data", art / "data.npz", "--out", art / "data.npz", "--epochs", "1"), 2)


# ----------------------------------------------------------------------------- 3. one process per run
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
    """The issue's SIGSTOP case: the state is read again under the lock."""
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


# ----------------------------------------------------------------------------- 4. reproduce's workers
def _children(pid: int) -> set[int]:
    kids = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                try:
                    if b"resource_tracker" in (d / "cmdline").read_bytes():  # multiprocessing's, not a worker
                        continue
                except OSError:
                    continue
                kids.add(int(d.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _sigint_default() -> None:
    """In the child: Ctrl-C's default action. A shell without job control starts background jobs (e.g.
    a CI script run with `&`) with SIGINT ignored, and a Python started that way never sees Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _stop_reproduce(out: Path, how: str) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "PYTHONPATH": SRC, "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.Popen(CLI + ["reproduce", "--preset", "smoke", "--out", str(out), "--workers", "2", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True, preexec_fn=_sigint_default)
    deadline = time.time() + 600
    while time.time() < deadline and not list(out.glob("runs/**/config.json")):
        time.sleep(0.1)
    workers = _children(proc.pid)
    assert len(workers) == 2  # the two workers
    if how == "SIGTERM":
        os.kill(proc.pid, signal.SIGTERM)  # the driver only, as `kill PID` does
    else:
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the whole group
    deadline = time.time() + 120
    while proc.poll() is None and time.time() < deadline:  # the lock goes last: only when no worker is left
        try:
            with DirectoryLock(out):
                assert not any(_alive(w) for w in workers), "the lock was released while workers still ran"
        except UsageError:  # still held
            pass
        time.sleep(0.02)
    _, err = proc.communicate(timeout=120)
    deadline = time.time() + 30
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "workers outlived the driver"
    return proc, err


@pytest.mark.parametrize("how,status", [("SIGTERM", 128 + signal.SIGTERM), ("SIGINT", 128 + signal.SIGINT)])
def test_stopping_reproduce_stops_its_workers_then_releases_the_lock(tmp_path, how, status):
    out = tmp_path / "sweep"
    proc, err = _stop_reproduce(out, how)
    assert proc.returncode == status, err
    lines = err.strip().splitlines()  # the workers may have warned (a 3-epoch VAE collapses); nothing else
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "run the same command again" in lines[-1] and all(x.startswith("warning:") for x in lines[:-1]), err
    with DirectoryLock(out):  # released
        pass
    assert not list(out.rglob(".*.tmp"))
    r = run_cli("reproduce", "--preset", "smoke", "--out", out, "--workers", "2", "--json", timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["failed"] == []


# ----------------------------------------------------------------------------- 5. truncated runs
def _cut_rows(path: Path, keep: int) -> None:
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[: 1 + keep]))


def test_truncated_csvs_make_a_run_incomplete_not_used(art, scratch):
    from introspect.experiments.analysis.summarize import summarize_sweep

    good = copy_run(art, scratch / "good")
    short_eval = copy_run(art, scratch / "short_eval")
    _cut_rows(short_eval / "eval.csv", 1)
    cut_train = copy_run(art, scratch / "cut_train")
    text = (cut_train / "train.csv").read_text()
    (cut_train / "train.csv").write_text(text[: len(text) - 7])  # mid-line
    short_train = copy_run(art, scratch / "short_train")
    _cut_rows(short_train / "train.csv", 8)
    runs = {(2, 0.0, "bbrl"): [good, short_eval, cut_train, short_train]}
    s = summarize_sweep(runs, n_resamples=100)
    assert (s.n_runs.used, s.n_runs.failed) == (1, 3)
    reasons = {Path(f.run_dir).name: f.reason for f in s.failed}
    assert "1 of the 2 evaluations" in reasons["short_eval"] and "incomplete" in reasons["short_eval"]
    assert "cut short" in reasons["cut_train"]
    assert "8 of the 12 training episodes" in reasons["short_train"]


def test_report_lists_a_truncated_run_as_incomplete(art, scratch):
    from introspect.experiments.layout import RunKey
    from introspect.experiments.presets import PRESETS
    from introspect.experiments.sweep.plan import plan

    def run_dir(*key):
        return RunKey(*key).folder

    root = scratch / "sweep"
    root.mkdir()
    smoke = PRESETS["smoke"]
    (root / "preset.json").write_text(json.dumps(asdict(smoke)))
    jobs = {j.output_dir: j for j in plan(smoke).jobs}
    for variant in ("bbrl", "bbrl_scaled"):  # two finished runs of the preset's size (12 episodes, eval every 6)
        out = copy_run(art, root / run_dir(2, 0.0, variant, 0))
        # the identity the plan gives that place: the runs are the preset's, only one is cut short
        (out / "config.json").write_text(json.dumps(jobs[run_dir(2, 0.0, variant, 0)].spec.identity()))
    _cut_rows(root / run_dir(2, 0.0, "bbrl_scaled", 0) / "eval.csv", 1)
    code, err = main("report", root, "--json")
    assert code == 0, err
    summary = json.loads((root / "summary.json").read_text())
    failed = {f["run_dir"]: f["reason"] for f in summary["failed"]}
    assert "incomplete" in failed[run_dir(2, 0.0, "bbrl_scaled", 0)]
    assert summary["n_runs"]["used"] == 1
    assert "incomplete" in (root / "report.md").read_text()


# ----------------------------------------------------------------------------- 6. VAE resume identity
@pytest.fixture()
def vae_ckpt(art, scratch, monkeypatch):
    """A VAE run killed after its first epoch: out.ckpt and out.csv, no model."""
    from introspect.introspection import jobs
    from introspect.introspection.vae import VAEConfig

    real = jobs.train_vae

    def killed(*a, checkpoint_fn, **k):
        def after_first(ck):
            checkpoint_fn(ck)
            raise KeyboardInterrupt

        return real(*a, checkpoint_fn=after_first, **k)

    monkeypatch.setattr(jobs, "train_vae", killed)
    with pytest.raises(KeyboardInterrupt):
        jobs.train_vae_job(art / "data.npz", scratch / "v.pt", VAEConfig(epochs=3, seed=0))
    monkeypatch.setattr(jobs, "train_vae", real)
    assert (scratch / "v.ckpt").exists() and not (scratch / "v.pt").exists()
    return scratch / "v.pt"


@pytest.mark.parametrize("change,field", [(["--data", "twin.npz"], "--data"), (["--lr", "0.002"], "--lr"),
                                          (["--seed", "1"], "--seed"), (["--no-standardize"], "--no-standardize")])
def test_train_vae_resume_refuses_another_identity(art, vae_ckpt, change, field):
    args = {"--data": str(art / "data.npz"), "--epochs": "3", "--seed": "0"}
    flags = []
    if change[0] == "--no-standardize":
        flags = ["--no-standardize"]
    else:
        args[change[0]] = str(art / change[1]) if change[0] == "--data" else change[1]
    before = snapshot(vae_ckpt.parent)
    line = refused(main("train-vae", "--out", vae_ckpt, *[x for kv in args.items() for x in kv], *flags), 2,
                   "cannot resume")
    assert field in line
    assert snapshot(vae_ckpt.parent) == before
    code, err = main("train-vae", "--data", art / "data.npz", "--out", vae_ckpt, "--epochs", "3", "--json")
    assert code == 0, err
    info = json.loads(vae_ckpt.with_suffix(".json").read_text())
    assert info["data_sha256"] == hashlib.sha256((art / "data.npz").read_bytes()).hexdigest()
    assert info["split_seed"] == 0 and len(vae_ckpt.with_suffix(".csv").read_text().splitlines()) == 4


def test_train_vae_resume_continues_to_more_epochs_and_refuses_another_lr(art, vae_ckpt):
    """The command line resumes by the library's rule (one copy of it): more --epochs continue the run, as a
    fresh run of that many epochs goes; another --lr is refused, exit 2, one line, nothing touched."""
    from introspect.loading import safe_torch_load

    data = art / "data.npz"
    before = snapshot(vae_ckpt.parent)
    line = refused(main("train-vae", "--data", data, "--out", vae_ckpt, "--epochs", "5", "--lr", "0.002"), 2,
                   "cannot resume")
    assert "--lr (saved 0.001, now 0.002)" in line and snapshot(vae_ckpt.parent) == before
    code, err = main("train-vae", "--data", data, "--out", vae_ckpt, "--epochs", "5")  # 3 when it was killed
    assert code == 0, err
    assert not vae_ckpt.with_suffix(".ckpt").exists()
    fresh = vae_ckpt.parent / "fresh.pt"
    code, err = main("train-vae", "--data", data, "--out", fresh, "--epochs", "5")
    assert code == 0, err
    assert fresh.with_suffix(".csv").read_text() == vae_ckpt.with_suffix(".csv").read_text()  # 5 epochs, the same
    a, b = safe_torch_load(fresh), safe_torch_load(vae_ckpt)
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)


def test_train_vae_resume_refuses_a_checkpoint_whose_contents_do_not_fit(vae_ckpt, art):
    """A checkpoint of this run whose contents do not load: exit 2 and one line naming what, nothing touched
    (what the validation finds, not whatever torch raises)."""
    import torch

    ckpt = vae_ckpt.with_suffix(".ckpt")
    ck = torch.load(ckpt, weights_only=True)
    torch.save({**ck, "rng_state": torch.zeros(3, dtype=torch.uint8)}, ckpt)
    before = snapshot(vae_ckpt.parent)
    line = refused(main("train-vae", "--data", art / "data.npz", "--out", vae_ckpt, "--epochs", "3"), 2,
                   "cannot resume")
    assert "rng_state" in line and "remove it to start over" in line
    assert snapshot(vae_ckpt.parent) == before


# ----------------------------------------------------------------------------- 7. tsne: data and VAE together
def test_tsne_refuses_data_the_vae_was_not_trained_on(art, scratch):
    vae = art / "vae.pt"
    refused(main("tsne", "--data", art / "noisy.npz", "--vae", vae, "--out", scratch / "t.png"), 2, "noise")
    refused(main("tsne", "--data", art / "twin.npz", "--vae", vae, "--out", scratch / "t.png"), 2, "sha256")
    refused(main("tsne", "--data", art / "data.npz", "--vae", vae, "--out", scratch / "t.png", "--seed", "1"), 2,
            "validation split")
    assert list(scratch.iterdir()) == []


def test_tsne_uses_the_vaes_split_seed(art, scratch):
    from introspect.introspection.jobs import TsneConfig, train_vae_job, tsne_job
    from introspect.introspection.vae import VAEConfig

    train_vae_job(art / "data.npz", scratch / "v3.pt", VAEConfig(epochs=1, seed=3))
    r = tsne_job(art / "data.npz", scratch / "v3.pt", scratch / "t.png", TsneConfig(max_points=100))
    assert r.split_seed == 3
    assert json.loads((scratch / "v3.json").read_text())["split_seed"] == 3


# ----------------------------------------------------------------------------- 8. one line, not a traceback
def _as_nobody():
    """In the child, before exec: root without the capabilities that bypass file permissions
    (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH), so a folder's mode bits hold as for any user."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):  # PR_CAPBSET_DROP: gone from the capabilities the exec'd program gets
        if libc.prctl(24, cap, 0, 0, 0) != 0:
            os._exit(98)


@pytest.mark.skipif(not ROOT, reason="drops root's permission override in a child")
def test_unwritable_output_folder_is_one_line_exit_1_before_work(art, scratch):
    locked = scratch / "ro"
    locked.mkdir()
    os.chmod(locked, 0o555)
    env = {"HOME": str(scratch), "MPLCONFIGDIR": str(scratch / "mpl")}
    cases = [
        ["train-choreographer", "--out", locked / "run", "--variant", "bbrl", "--episodes", "4", "--eval-every", "2"],
        ["train-behaviours", "--out", locked / "b", "--episodes", "2", "2", "2"],
        ["collect-activations", "--out", locked / "a.npz", "--episodes", "2"],
        ["train-vae", "--data", art / "data.npz", "--out", locked / "v.pt", "--epochs", "1"],
        ["tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", locked / "t.png"],
        ["render", "--out", locked / "x.gif"],
        ["reproduce", "--preset", "smoke", "--out", locked / "sweep"],
    ]
    for args in cases:
        t = time.time()
        r = run_cli(*args, "--json", preexec_fn=_as_nobody, env=env)
        refused(r, 1, "permission denied")
        assert time.time() - t < 30  # refused before the work
    assert list(locked.iterdir()) == []


def _in_private_mount(tmp: Path, opts: str, *args) -> subprocess.CompletedProcess:
    """Run the CLI with a fresh tmpfs (mount options ``opts``) on ``tmp``, in a private mount
    namespace (gone with the process); prints what the tmpfs holds afterwards."""
    script = 'mount -t tmpfs -o "$1" tmpfs "$2" || exit 99; shift 2; "$@"; rc=$?; ls -A "$TMPFS"; exit $rc'
    env = {**os.environ, "PYTHONPATH": SRC, "PYTHONDONTWRITEBYTECODE": "1", "TMPFS": str(tmp)}
    return subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh", opts, str(tmp),
                           *CLI, *[str(a) for a in args]], capture_output=True, text=True, timeout=600, env=env)


@pytest.mark.skipif(not ROOT or shutil.which("unshare") is None, reason="needs root to mount a tmpfs")
def test_read_only_filesystem_and_full_disk_are_one_line_exit_1(art, scratch):
    mnt = scratch / "mnt"
    mnt.mkdir()
    r = _in_private_mount(mnt, "ro", "train-vae", "--data", art / "data.npz", "--out", mnt / "v.pt", "--epochs", "1",
                          "--json")
    if r.returncode == 99:
        pytest.skip("cannot mount a tmpfs here")
    assert r.returncode == 1 and "read-only" in r.stderr.lower() and len(r.stderr.strip().splitlines()) == 1, r.stderr
    for args in (["train-vae", "--data", art / "data.npz", "--out", mnt / "v.pt", "--epochs", "1"],
                 ["tsne", "--data", art / "data.npz", "--vae", art / "vae.pt", "--out", mnt / "t.png",
                  "--max-points", "100"],
                 ["train-choreographer", "--out", mnt / "run", "--variant", "bbrl", "--episodes", "2",
                  "--eval-every", "2", "--eval-episodes", "1"],
                 ["train-behaviours", "--out", mnt / "b", "--episodes", "2", "2", "2"],
                 ["collect-activations", "--out", mnt / "a.npz", "--episodes", "2"],
                 ["render", "--out", mnt / "x.gif"],
                 ["reproduce", "--preset", "smoke", "--out", mnt / "sweep", "--workers", "1"]):
        r = _in_private_mount(mnt, "size=4k", *args, "--json")  # the model, the PNG, the checkpoint do not fit
        assert r.returncode == 1, r.stderr
        one_line(r.stderr, "no space left")
        assert ".tmp" not in r.stdout  # no half-written temp file left behind


def test_reproduce_out_naming_a_file_or_device(scratch):
    (scratch / "f").write_text("keep\n")
    refused(main("reproduce", "--preset", "smoke", "--out", scratch / "f"), 2, "not a folder")
    refused(main("reproduce", "--preset", "smoke", "--out", "/dev/null"), 2, "not a folder")
    assert (scratch / "f").read_text() == "keep\n" and stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_report_on_bad_folders_and_presets(scratch):
    from introspect.experiments.presets import PRESETS

    root = scratch / "sweep"
    root.mkdir()
    (root / "preset.json").write_text("[1]\n")
    refused(main("report", root), 2, "not a preset")
    bad = {**asdict(PRESETS["smoke"]), "episodes": "many"}
    (root / "preset.json").write_text(json.dumps(bad))
    refused(main("report", root), 2, "episodes")
    (root / "preset.json").write_text(json.dumps({**asdict(PRESETS["smoke"]), "eval_every": -3}))
    refused(main("report", root), 2, "eval_every")
    for field, huge in (("exp2_seeds", 10**12), ("episodes", 10**12), ("tsne_points", 10**12),
                        ("behaviour_episodes", [4, 4, 10**12])):  # issue 26: report grew without bound
        (root / "preset.json").write_text(json.dumps({**asdict(PRESETS["smoke"]), field: huge}))
        refused(main("report", root), 2, f"preset field {field}")
    (root / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"])))
    if not ROOT:
        return
    env = {"HOME": str(scratch), "MPLCONFIGDIR": str(scratch / "mpl")}
    os.chmod(root, 0o777)
    (root / "runs").mkdir()
    os.chmod(root / "runs", 0)  # an unreadable run folder: its runs are listed as failed, the report is made
    r = run_cli("report", root, "--json", preexec_fn=_as_nobody, env=env)
    assert r.returncode == 0, r.stderr
    assert all("Permission denied" in f["reason"] for f in json.loads((root / "summary.json").read_text())["failed"])
    os.chmod(root, 0)  # the sweep folder itself unreadable: one line, exit 1
    try:
        refused(run_cli("report", root, preexec_fn=_as_nobody, env=env), 1, "permission denied")
    finally:
        os.chmod(root, 0o755)
        os.chmod(root / "runs", 0o755)


@pytest.mark.parametrize("args,needle", [
    (["train-choreographer", "--out", "{s}/r", "--variant", "bbrl", "--seed", str(2**63 + 1)], "seed"),
    (["train-vae", "--data", "{a}/data.npz", "--out", "{s}/v.pt", "--seed", str(2**64)], "seed"),
    (["tsne", "--data", "{a}/data.npz", "--vae", "{a}/vae.pt", "--out", "{s}/t.png", "--seed", str(2**32)], "seed"),
    (["tsne", "--data", "{a}/data.npz", "--vae", "{a}/vae.pt", "--out", "{s}/t.png", "--max-points", "1"],
     "at least"),
    (["train-choreographer", "--out", "{s}/r", "--variant", "bbrl", "--episodes", "1000000000000"], "limit"),
    (["collect-activations", "--out", "{s}/a.npz", "--episodes", "100000000"], "limit"),
    (["reproduce", "--out", "{s}/x", "--workers", "100000"], "limit"),
    (["render", "--out", "{s}/x.gif", "--episode", "-1"], "at least"),
])
def test_bad_values_are_one_line(art, scratch, args, needle):
    refused(main(*[a.format(s=scratch, a=art) for a in args]), 2, needle)
    assert list(scratch.iterdir()) == []


def test_labels_shaped_n_by_1(art, scratch):
    d = dict(np.load(art / "data.npz"))
    d["labels"] = d["labels"][:, None]
    np.savez(scratch / "bad.npz", **d)
    refused(main("train-vae", "--data", scratch / "bad.npz", "--out", scratch / "v.pt"), 2, "labels")
    refused(main("tsne", "--data", scratch / "bad.npz", "--vae", art / "vae.pt", "--out", scratch / "t.png"), 2,
            "labels")
    assert sorted(p.name for p in scratch.iterdir()) == ["bad.npz"]


def test_config_json_of_a_list(art, scratch):
    shutil.copy(art / "vae.pt", scratch / "vae.pt")
    (scratch / "vae.json").write_text("[]\n")
    refused(main("train-choreographer", "--out", scratch / "r", "--variant", "means", "--vae", scratch / "vae.pt",
                 "--episodes", "2", "--eval-every", "2"), 2, "JSON list")
    refused(main("tsne", "--data", art / "data.npz", "--vae", scratch / "vae.pt", "--out", scratch / "t.png"), 2,
            "JSON list")
    run = copy_run(art, scratch / "run")
    (run / "config.json").write_text("[]\n")
    refused(main("train-choreographer", "--out", run, "--variant", "bbrl", "--episodes", "12", "--eval-every", "6",
                 "--eval-episodes", "1"), 2, "not a run config")
    refused(main("render", "--run", run, "--out", scratch / "x.gif"), 2, "not a run config")
    assert not (scratch / "x.gif").exists() and not (scratch / "r").exists()


def test_checkpoint_missing_a_key(scratch):
    import torch

    from introspect.choreographer.config import ChoreographerConfig

    out = scratch / "run"
    cmd = ["train-choreographer", "--out", out, "--variant", "bbrl", "--episodes", "4", "--eval-every", "2",
           "--eval-episodes", "1"]

    # the config.json of exactly this command, then a checkpoint without its optimizer
    cfg = ChoreographerConfig(variant="bbrl", episodes=4, eval_every=2, eval_episodes=1)
    out.mkdir()
    (out / "config.json").write_text(json.dumps({**asdict(cfg), "behaviours": "shipped", "vae": None}))
    torch.save({"model": {}, "readout": {}, "torch_rng": torch.get_rng_state(), "episode": 0, "train": [],
                "eval": []}, out / "checkpoint.pt")
    before = snapshot(out)
    refused(main(*cmd), 2, "'optimizer'")
    assert snapshot(out, ignore=(".lock",)) == before


def test_render_out_naming_a_folder_refused_before_work(scratch):
    (scratch / "x.gif").mkdir()
    t = time.time()
    refused(main("render", "--out", scratch / "x.gif"), 2, "folder")
    assert time.time() - t < 5


def _interrupted_while_python_loads_the_cli(err: str) -> bool:
    """The one known window: Ctrl-C while Python still loads the CLI module and what it imports at module
    level (argparse, the package), before ``main`` can handle it: no frame runs a function of introspect's."""
    lines = err.strip().splitlines()
    frames = [ln.strip() for ln in lines if ln.strip().startswith("File ")]
    ours_running = [f for f in frames if "introspect" in f.split(",")[0] and not f.endswith("in <module>")]
    return bool(lines) and lines[0].startswith("Traceback") and lines[-1].strip() == "KeyboardInterrupt" \
        and bool(frames) and not ours_running


def test_ctrl_c_at_any_moment_of_startup_is_one_line(scratch):
    env = {**os.environ, "PYTHONPATH": SRC, "PYTHONDONTWRITEBYTECODE": "1"}
    for i, delay in enumerate((0.05, 0.15, 0.3, 0.5, 0.8, 1.2, 1.8, 2.5)):
        proc = subprocess.Popen(CLI + ["train-choreographer", "--out", str(scratch / f"r{i}"), "--variant", "bbrl",
                                       "--episodes", "400", "--eval-every", "200", "--json"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                                preexec_fn=_sigint_default)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        if err.startswith("Could not import runpy module"):
            continue  # CPython's own start-up, before `-m` runs any module (a loaded machine reaches it late)
        assert proc.returncode in (130, -signal.SIGINT), (delay, proc.returncode, err)
        if _interrupted_while_python_loads_the_cli(err):
            continue  # python -m introspect.cli: Python is still loading the CLI module (the console script has no gap)
        assert "Traceback" not in err and len(err.strip().splitlines()) <= 1, (delay, err)


CONSOLE_SCRIPT = Path(sys.executable).parent / "introspect"  # _introspect_entry.main, what users run


def _burn(seconds: float) -> None:
    end = time.time() + seconds
    while time.time() < end:
        pass


def _before_the_console_scripts_first_line(returncode: int, err: str) -> bool:
    """CPython's own start-up (site import), or the pip-made wrapper still finding ``_introspect_entry``: the
    few ms before any line of ours runs, which no Python code can cover."""
    lines = [ln.strip() for ln in err.strip().splitlines()]
    if err.startswith("Fatal Python error: init_import_site") or (returncode == -signal.SIGINT and not err):
        return True
    # the traceback's frames: the wrapper's import line, then only importlib's own (finding the module)
    frames = [ln for ln in lines if ln.startswith('File "')]
    return (returncode == -signal.SIGINT and lines[-1:] == ["KeyboardInterrupt"]
            and "from _introspect_entry import main" in lines and bool(frames) and frames[0].endswith("in <module>")
            and all(f.startswith('File "<frozen importlib') for f in frames[1:]))


def _ctrl_c_at(moments: list[float], scratch: Path, loaded: bool) -> list[tuple[float, int]]:
    """SIGINT ``moment`` s after the console script starts a short run; every outcome must be one line and
    exit 130, or (the signal came after the work was done) the finished run and exit 0. Never 0 with the
    run unfinished (a lost signal), never a traceback. The one window left is before the console script's
    first line (CPython's start-up, the wrapper finding the module): recorded as None."""
    import multiprocessing

    fork = multiprocessing.get_context("fork")
    burners = [fork.Process(target=_burn, args=(600,)) for _ in range(2 if loaded else 0)]
    for b in burners:
        b.start()
    outcomes = []
    try:
        for i, moment in enumerate(moments):
            out = scratch / f"{'l' if loaded else 'u'}{i}"
            proc = subprocess.Popen([str(CONSOLE_SCRIPT), "train-choreographer", "--out", str(out), "--variant",
                                     "bbrl", "--episodes", "20", "--eval-every", "10", "--eval-episodes", "1",
                                     "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    preexec_fn=_sigint_default)
            time.sleep(moment)
            proc.send_signal(signal.SIGINT)
            stdout, err = proc.communicate(timeout=300)
            lines = err.strip().splitlines()
            if _before_the_console_scripts_first_line(proc.returncode, err):
                outcomes.append((moment, None))
                continue
            assert "Traceback" not in err, (moment, loaded, err)
            if proc.returncode == 0:  # it had finished: the whole run is there
                assert (out / "result.json").exists() and json.loads(stdout.strip().splitlines()[-1])["episodes"] == 20
                assert lines == [], (moment, err)
            else:
                assert proc.returncode == 130 and len(lines) == 1 and "interrupted" in lines[0], (moment, loaded, err)
                assert not (out / "result.json").exists() or "finished work is kept" in lines[0]
            outcomes.append((moment, proc.returncode))
    finally:
        for b in burners:
            b.terminate()
            b.join()
    return outcomes


def test_ctrl_c_during_the_console_scripts_startup(scratch):
    """Issue 26, defect 4: a handful of moments on an unloaded machine (the slow test: 20 x 2 loads)."""
    outcomes = _ctrl_c_at([0.02, 0.1, 0.3, 0.8, 1.5], scratch, loaded=False)
    assert any(rc == 130 for _, rc in outcomes)


@pytest.mark.slow
@pytest.mark.parametrize("loaded", [False, True])
def test_ctrl_c_at_twenty_moments_of_startup(scratch, loaded):
    outcomes = _ctrl_c_at([0.01 + 0.15 * k for k in range(20)], scratch, loaded=loaded)
    assert any(rc == 130 for _, rc in outcomes)


# ----------------------------------------------------------------------------- 9. minor
@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_honour_the_umask(art, scratch, mask, mode):
    r = run_cli("train-vae", "--data", art / "data.npz", "--out", scratch / "v.pt", "--epochs", "1", "--json",
                preexec_fn=lambda: os.umask(mask))
    assert r.returncode == 0, r.stderr
    for name in ("v.pt", "v.csv", "v.json"):
        assert stat.S_IMODE(os.stat(scratch / name).st_mode) == mode, name


def test_preset_override_mismatch_names_the_field(scratch):
    from introspect.experiments.presets import PRESETS

    (scratch / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"])))
    line = refused(main("reproduce", "--preset", "smoke", "--episodes", "18", "--out", scratch), 2, "episodes 12")
    assert "18" in line


def test_bare_introspect_is_one_line_on_stderr():
    r = run_cli()
    assert r.returncode == 2 and r.stdout == ""
    one_line(r.stderr, "choose a command")


def test_machine_fault_while_writing_leaves_the_old_file(scratch, monkeypatch):
    target = scratch / "f.json"
    target.write_text("old\n")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(MachineFault, match="No space left"):
        atomic_write_bytes(target, b"new")
    assert target.read_text() == "old\n" and sorted(p.name for p in scratch.iterdir()) == ["f.json"]


# ----------------------------------------------------------------------------- fuzz
NAME = st.text(alphabet="abcXYZ019-_ .é€", min_size=1, max_size=12).filter(lambda s: s.strip(" .") and "/" not in s)


@st.composite
def bad_command(draw, art: Path, scratch: Path, outside: Path):
    """A command whose arguments hold at least one thing it must refuse: a path that is missing, a
    folder, a FIFO, garbage, another artifact, a name colliding with its own files; or a bad value."""
    name = draw(NAME)
    garbage = outside / "garbage.bin"
    fifo = outside / "fifo"
    bad_in = draw(st.sampled_from([scratch / "missing" / name, outside, garbage, fifo, outside / "empty",
                                   outside / "list.json"]))
    bad_out = draw(st.sampled_from([outside, fifo, garbage / name, Path("/dev/null"), art / "data.npz",
                                    art / "vae.pt", art / "run" / "eval.csv"]))
    bad_int = draw(st.sampled_from(["0", "-1", "x", "1e3", "", str(2**64), "99999999999999", "nan"]))
    bad_seed = draw(st.sampled_from(["-1", "x", "1e3", "", str(2**64), str(2**32), "nan"]))
    bad_noise = draw(st.sampled_from(["-0.1", "1.5", "nan", "inf", "x", ""]))
    kind = draw(st.sampled_from(["train-choreographer", "train-behaviours", "collect-activations", "train-vae",
                                 "tsne", "render", "reproduce", "report", "evaluate-behaviours", "expert"]))
    which = draw(st.integers(0, 3))
    s = scratch
    if kind == "train-choreographer":
        args = {"--out": s / name, "--variant": "bbrl", "--episodes": "4", "--eval-every": "2",
                "--eval-episodes": "1"}
        bad = [("--out", bad_out), ("--behaviours", bad_in), ("--episodes", bad_int), ("--variant", name)]
    elif kind == "train-behaviours":
        args = {"--out": s / name, "--episodes": ["2", "2", "2"]}
        bad = [("--out", bad_out), ("--init", bad_in), ("--episodes", [bad_int, "2", "2"]),
               ("--checkpoint-every", bad_int)]
    elif kind == "collect-activations":
        args = {"--out": s / f"{name}.npz", "--episodes": "2"}
        bad = [("--out", bad_out), ("--behaviours", bad_in), ("--episodes", bad_int), ("--noise", bad_noise)]
    elif kind == "train-vae":
        args = {"--data": art / "data.npz", "--out": s / f"{name}.pt", "--epochs": "1"}
        suffix = draw(st.sampled_from([".csv", ".json", ".ckpt", ".FAILED"]))
        bad = [("--out", bad_out), ("--data", bad_in), ("--epochs", bad_int), ("--out", s / f"{name}{suffix}")]
    elif kind == "tsne":
        args = {"--data": art / "data.npz", "--vae": art / "vae.pt", "--out": s / f"{name}.png",
                "--max-points": "50"}
        bad = [("--out", bad_out), ("--data", bad_in), ("--vae", bad_in), ("--max-points", bad_int),
               ("--out", s / f"{name}.jpg"), ("--data", art / "noisy.npz")]
    elif kind == "render":
        args = {"--out": s / f"{name}.gif", "--run": art / "run"}
        bad = [("--out", bad_out), ("--run", bad_in), ("--behaviours", bad_in), ("--episode", bad_seed)]
    elif kind == "reproduce":
        args = {"--preset": "smoke", "--out": s / name}
        bad = [("--out", bad_out), ("--out", art), ("--workers", bad_int), ("--seeds", bad_int),
               ("--preset", name)]
    elif kind == "report":
        args = {"dir": s / name}
        bad = [("dir", bad_in), ("dir", art), ("dir", outside)]
    elif kind == "evaluate-behaviours":
        args = {"--episodes": "1"}
        bad = [("--behaviours", bad_in), ("--episodes", bad_int), ("--noise", bad_noise)]
    else:
        args = {"--episodes": "1"}
        bad = [("--episodes", bad_int), ("--noise", bad_noise), ("--seed", bad_seed)]
    key, value = bad[which % len(bad)]
    args[key] = value
    argv = [kind]
    for k, v in args.items():
        if k == "dir":
            argv.append(str(v))
        else:
            argv += [k, *(map(str, v) if isinstance(v, list) else [str(v)])]
    return argv


@pytest.fixture(scope="module")
def outside(art):
    d = Path(tempfile.mkdtemp(prefix="introspect-outside-"))
    (d / "garbage.bin").write_bytes(os.urandom(300))
    (d / "empty").write_bytes(b"")
    (d / "list.json").write_text("[]\n")
    (d / "keep.txt").write_text("keep\n")
    os.mkfifo(d / "fifo")
    yield d
    shutil.rmtree(d, ignore_errors=True)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_bad_paths_names_values(art, outside, data):
    before_art, before_outside = snapshot(art), snapshot(outside)
    scratch = Path(tempfile.mkdtemp(prefix="introspect-fuzz-"))
    try:
        argv = data.draw(bad_command(art, scratch, outside))
        t = time.time()
        code, err = main(*argv)
        assert code in (1, 2), (argv, code, err)
        one_line(err)
        assert time.time() - t < 20, argv  # refused before any long work
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    assert snapshot(art) == before_art and snapshot(outside) == before_outside
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-10**15, max_value=10**15)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=8)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(field=st.sampled_from(sorted(f.name for f in fields(__import__("introspect.experiments.presets",
                                                                      fromlist=["Preset"]).Preset))),
       value=_JSON_VALUES)
def test_fuzz_preset_json(field, value):
    """Issue 26: any value of any preset.json field is refused with one line, or is a valid preset."""
    from introspect.experiments.presets import PRESETS

    root = Path(tempfile.mkdtemp(prefix="introspect-fuzz-preset-"))
    try:
        (root / "preset.json").write_text(json.dumps({**asdict(PRESETS["smoke"]), field: value}))
        t = time.time()
        code, err = main("report", root)
        assert code in (0, 2), (field, value, code, err)
        if code == 2:
            one_line(err)
        assert time.time() - t < 60, (field, value)
    finally:
        shutil.rmtree(root, ignore_errors=True)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(config=_JSON_VALUES | st.dictionaries(st.sampled_from(["variant", "seed", "episodes", "eval_every", "noise",
                                                              "lr", "behaviours", "vae", "machine"]),
                                             _JSON_VALUES, max_size=6))
def test_fuzz_run_config_json(art, config):
    """Issue 26: whatever a finished run's config.json holds, report never uses it unless it is the planned run,
    and never fails with anything but one line."""
    from introspect.experiments.layout import RunKey
    from introspect.experiments.presets import PRESETS

    def run_dir(*key):
        return RunKey(*key).folder

    root = Path(tempfile.mkdtemp(prefix="introspect-fuzz-run-"))
    try:
        (root / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"])))
        out = copy_run(art, root / run_dir(2, 0.0, "bbrl", 0))
        (out / "config.json").write_text(json.dumps(config))
        code, err = main("report", root, "--json")
        assert code in (0, 2), (config, code, err)
        if code == 2:
            one_line(err)
        else:
            assert json.loads((root / "summary.json").read_text())["n_runs"]["used"] == 0
    finally:
        shutil.rmtree(root, ignore_errors=True)


def test_a_ctrl_c_during_the_package_imports_is_held_until_they_end():
    """numpy turns a KeyboardInterrupt raised inside its C import into an ImportError (a traceback): the
    package's imports hold a Ctrl-C until they end, then exit 130 with one line; the handler comes back."""
    import introspect.signals

    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # a test before may have set another
    try:
        reached_the_end = []
        with pytest.raises(SystemExit) as exit_:
            with introspect.signals.ctrl_c_deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the handler runs here: no KeyboardInterrupt inside the block
                reached_the_end.append(True)
        assert exit_.value.code == 130 and reached_the_end == [True]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, before)
