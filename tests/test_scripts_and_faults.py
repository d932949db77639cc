"""The scripts that copy a sweep (scripts/publish_report.py, scripts/sweep_carry.py) keep the command line's
contract, and a failed job's fault reaches the user.

The scripts run as a user runs them, in a process of their own, from a copy of ``scripts/`` in a temporary
repository (so publish_report writes into that repository's ``docs/``), on sweep folders made by hand:
bad input is one line and exit 2, a fault of the machine one line and exit 1, no traceback, nothing left
behind; no symbolic link is followed out of the sweep and no copy is more readable than its source.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from dataclasses import asdict
from pathlib import Path

import pytest

from introspect.experiments.presets import PRESETS

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ("publish_report.py", "sweep_carry.py", "making_of.py", "safe_copy.py", "script_main.py")
CLI = [sys.executable, "-m", "introspect.cli"]
HEADER = "introspect reproduce --preset smoke on a 2-core test machine, commit abc1234, 20 s"


# ----------------------------------------------------------------------------- scripts and sweep folders made by hand
@pytest.fixture()
def repo(tmp_path) -> Path:
    """A repository of the scripts alone: ``repo/scripts/`` (copied) and ``repo/docs/``."""
    root = tmp_path / "repo"
    (root / "scripts").mkdir(parents=True)
    (root / "docs").mkdir()
    for name in SCRIPTS:
        if (ROOT / "scripts" / name).exists():
            shutil.copy(ROOT / "scripts" / name, root / "scripts" / name)
    return root


def _script(repo: Path, name: str, *args, wrapper: str = "") -> subprocess.CompletedProcess:
    """``python scripts/NAME ARGS`` in ``repo``; ``wrapper``: Python run first in that process (a fault
    injected into the os module), then the script as ``__main__``."""
    script = repo / "scripts" / name
    if wrapper:
        code = (f"import runpy, sys\nsys.path.insert(0, {str(script.parent)!r})\n"
                f"sys.argv = [{str(script)!r}, *{[str(a) for a in args]!r}]\n{textwrap.dedent(wrapper)}\n"
                f"runpy.run_path({str(script)!r}, run_name='__main__')\n")
        cmd = [sys.executable, "-c", code]
    else:
        cmd = [sys.executable, str(script), *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=repo)


def _one_line(r: subprocess.CompletedProcess, status: int, *needles: str) -> str:
    err = r.stderr.strip()
    assert r.returncode == status, (r.returncode, r.stdout[-2000:], r.stderr[-3000:])
    assert "Traceback" not in r.stderr and len(err.splitlines()) == 1, r.stderr[-3000:]
    for needle in needles:
        assert needle in err, err
    return err


def _report_sweep(root: Path, figures: dict[str, bytes], summary: bytes = b'{"schema_version": 1}\n') -> Path:
    """A sweep folder holding a report: report.md showing each of ``figures``, summary.json, figures/."""
    root.mkdir(parents=True)
    shown = "".join(f"![{n}](figures/{n})\n\n" for n in figures)
    (root / "report.md").write_text(f"# Report\n\n{shown}done.\n")
    (root / "summary.json").write_bytes(summary)
    if figures:
        (root / "figures").mkdir()
        for name, data in figures.items():
            (root / "figures" / name).write_bytes(data)
    return root


FINISHED = "runs/exp2/noise_0.00/bbrl/seed_0"
UNFINISHED = "runs/exp2/noise_0.00/means/seed_0"


def _carry_sweep(root: Path) -> Path:
    """A sweep folder of the smoke preset: a finished run, an unfinished one, costs, a figure, a dataset."""
    root.mkdir(parents=True)
    (root / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"])))
    for rel, text in {f"{FINISHED}/config.json": "{}", f"{FINISHED}/train.csv": "episode\n0\n",
                      f"{FINISHED}/result.json": "{}", f"{UNFINISHED}/config.json": "{}",
                      "costs/sweep.json": "{}", "figures/fig3_bbrl_success.png": "png",
                      "introspection/noise_0.00/activations.npz": "npz", ".lock": "",
                      # experiment 4: a record (remade, not carried), finished tables, an unfinished brief run
                      "monitor/fixed/noise_0.00/monitor.npz": "npz", "monitor/fixed/noise_0.00/monitor.json": "{}",
                      "monitor/tables-failure/tables.json": "{}", "monitor/brief-choreographer/config.json": "{}",
                      }.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


# ----------------------------------------------------------------------------- a republication replaces all
def test_republishing_without_a_video_keeps_no_file_of_the_earlier_publication(repo, tmp_path):
    first = _report_sweep(tmp_path / "a", {"fig3.png": b"old png", "video.gif": b"old gif"})
    second = _report_sweep(tmp_path / "b", {"fig3.png": b"new png"})
    assert _script(repo, "publish_report.py", first, "results-x", "--header", HEADER).returncode == 0
    assert (repo / "docs/results-x/video.gif").read_bytes() == b"old gif"
    r = _script(repo, "publish_report.py", second, "results-x", "--header", HEADER, "--replace")
    assert r.returncode == 0, r.stderr
    assert _files(repo / "docs/results-x") == {"fig3.png", "summary.json"}
    assert (repo / "docs/results-x/fig3.png").read_bytes() == b"new png"
    assert "video.gif" not in (repo / "docs/results-x.md").read_text()
    assert sorted(p.name for p in (repo / "docs").iterdir()) == ["results-x", "results-x.md"]  # no temp left


@pytest.mark.parametrize("name", ["howto", "index", "baseline"])
def test_replace_refuses_what_is_not_an_earlier_publication(repo, tmp_path, name):
    """--replace over the docs' own sources (a guides folder, the front page, a folder of measured tables)
    is refused, naming it, and they stay as they were."""
    sweep = _report_sweep(tmp_path / "s", {"fig3.png": b"png"})
    docs = repo / "docs"
    if name == "howto":
        (docs / "howto").mkdir()
        (docs / "howto/run-on-ray.md").write_text("# a guide\n")
    elif name == "index":
        (docs / "index.md").write_text("# the front page\n")
    else:  # a page opening with a comment, beside a folder of data that is no publication
        (docs / "baseline.md").write_text("<!-- table: start -->\n# tables\n")
        (docs / "baseline/fe-shipped").mkdir(parents=True)
        (docs / "baseline/summary.json").write_text("{}")
    before = {p: p.read_bytes() for p in docs.rglob("*") if p.is_file()}
    r = _script(repo, "publish_report.py", sweep, name, "--header", HEADER, "--replace")
    _one_line(r, 2, name, "--replace replaces only")
    assert {p: p.read_bytes() for p in docs.rglob("*") if p.is_file()} == before


# ----------------------------------------------------------------------------- links and permissions
def _secret(tmp_path: Path) -> Path:
    secret = tmp_path / "secret"
    secret.write_text("root:x:0:0\n")
    secret.chmod(0o640)
    return secret


def test_publish_refuses_a_figure_that_is_a_symbolic_link(repo, tmp_path):
    sweep = _report_sweep(tmp_path / "s", {"fig3.png": b"png"})
    (sweep / "figures/zz.png").symlink_to(_secret(tmp_path))
    r = _script(repo, "publish_report.py", sweep, "results-x", "--header", HEADER)
    _one_line(r, 2, "zz.png", "symbolic link")
    assert list((repo / "docs").iterdir()) == []


@pytest.mark.parametrize(("header", "needle"), [("", "empty"), ("   ", "empty"),
                                                ("made --!><script>alert(1)</script>", "--!>"),
                                                ("a --> b", "-->"), ("<!-- nested", "<!--"), ("ends <!-", "<!-")])
def test_publish_refuses_a_header_that_would_end_its_html_comment(repo, tmp_path, header, needle):
    """The header goes into an HTML comment: what would close it (so that what follows goes live on the docs
    site), or an empty header, is refused; a command's flags ("--preset quick") are not."""
    sweep = _report_sweep(tmp_path / "s", {"fig3.png": b"png"})
    r = _script(repo, "publish_report.py", sweep, "results-x", "--header", header)
    _one_line(r, 2, needle if needle == "empty" else repr(needle))
    assert list((repo / "docs").iterdir()) == []


def test_publish_keeps_a_file_s_permissions_and_never_widens_them(repo, tmp_path):
    sweep = _report_sweep(tmp_path / "s", {"fig3.png": b"png"})
    (sweep / "summary.json").chmod(0o600)
    (sweep / "figures/fig3.png").chmod(0o640)
    assert _script(repo, "publish_report.py", sweep, "results-x", "--header", HEADER).returncode == 0
    assert stat.S_IMODE((repo / "docs/results-x/summary.json").stat().st_mode) == 0o600
    assert stat.S_IMODE((repo / "docs/results-x/fig3.png").stat().st_mode) == 0o640


def test_carry_refuses_a_symbolic_link_and_copies_nothing(repo, tmp_path):
    sweep = _carry_sweep(tmp_path / "s")
    (sweep / "figures/secret.png").symlink_to(_secret(tmp_path))
    dest = tmp_path / "dest"
    r = _script(repo, "sweep_carry.py", sweep, dest)
    _one_line(r, 2, "secret.png", "symbolic link")
    assert not dest.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["repo", "s", "secret"]


def test_carry_keeps_a_file_s_permissions_and_never_widens_them(repo, tmp_path):
    sweep = _carry_sweep(tmp_path / "s")
    (sweep / "figures/private.png").write_text("png")
    (sweep / "figures/private.png").chmod(0o640)
    dest = tmp_path / "dest"
    r = _script(repo, "sweep_carry.py", sweep, dest)
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE((dest / "figures/private.png").stat().st_mode) == 0o640
    assert stat.S_IMODE((dest / "costs/sweep.json").stat().st_mode) == \
        stat.S_IMODE((sweep / "costs/sweep.json").stat().st_mode)
    assert _files(dest) == {"preset.json", "costs/sweep.json", "figures/fig3_bbrl_success.png",
                            "figures/private.png", f"{FINISHED}/config.json", f"{FINISHED}/train.csv",
                            f"{FINISHED}/result.json", "monitor/tables-failure/tables.json"}
    assert "monitor/fixed/noise_0.00/ (a monitored record: remade)" in r.stdout
    assert "monitor/brief-choreographer/ (unfinished)" in r.stdout


def test_a_job_input_behind_a_symbolic_link_is_never_sent_to_a_worker(tmp_path):
    from introspect.errors import UsageError
    from introspect.experiments.sweep.launchers.ray import _input_bytes

    sweep = tmp_path / "s"
    (sweep / "behaviours").mkdir(parents=True)
    (sweep / "behaviours/behaviours.pt").symlink_to(_secret(tmp_path))
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere/vae.pt").write_bytes(b"weights")
    (sweep / "introspection").symlink_to(tmp_path / "elsewhere")
    (sweep / "own.json").write_bytes(b"{}")
    for rel in ("behaviours/behaviours.pt", "introspection/vae.pt"):
        with pytest.raises(UsageError, match="symbolic link"):
            _input_bytes(sweep, rel)
    assert _input_bytes(sweep, "own.json") == b"{}"


def test_the_report_refuses_a_video_that_is_a_symbolic_link(tmp_path):
    from introspect.errors import UsageError
    from introspect.experiments.analysis.build import _extra_images
    from introspect.experiments.layout import SweepLayout

    (tmp_path / "figures").mkdir()
    (tmp_path / "figures/video.gif").symlink_to(_secret(tmp_path))
    with pytest.raises(UsageError, match="video.gif.*symbolic link"):
        _extra_images(SweepLayout(tmp_path))


# ----------------------------------------------------------------------------- one line, nothing left behind
def test_publish_a_sweep_without_its_figures_is_one_line(repo, tmp_path):
    sweep = _report_sweep(tmp_path / "s", {"fig3.png": b"png"})
    shutil.rmtree(sweep / "figures")
    r = _script(repo, "publish_report.py", sweep, "results-x", "--header", HEADER)
    _one_line(r, 2, "figures/fig3.png")
    assert list((repo / "docs").iterdir()) == []


def test_publish_replace_over_a_file_is_one_line(repo, tmp_path):
    sweep = _report_sweep(tmp_path / "s", {"fig3.png": b"png"})
    (repo / "docs/results-x").write_text("not a publication")
    r = _script(repo, "publish_report.py", sweep, "results-x", "--header", HEADER, "--replace")
    _one_line(r, 2, "results-x", "not a folder")
    assert (repo / "docs/results-x").read_text() == "not a publication"
    assert sorted(p.name for p in (repo / "docs").iterdir()) == ["results-x"]


def test_carry_a_bad_preset_is_one_line(repo, tmp_path):
    sweep = _carry_sweep(tmp_path / "s")
    (sweep / "preset.json").write_text(json.dumps({"name": "smoke", "no_such_field": 1}))
    r = _script(repo, "sweep_carry.py", sweep, tmp_path / "dest")
    _one_line(r, 2, "preset.json")
    assert not (tmp_path / "dest").exists()


PRELOAD = ("import introspect.experiments.layout, introspect.experiments.presets, introspect.fileio, "
           "introspect.introspection.io, introspect.rundir")
FULL_DISK = PRELOAD + """
import errno, os
_real, _calls = os.fsync, []
def _fsync(fd):
    _calls.append(fd)
    if len(_calls) > 3:
        raise OSError(errno.ENOSPC, "No space left on device")
    return _real(fd)
os.fsync = _fsync
"""
READ_ONLY = PRELOAD + """
import errno, os
def _mkdir(path, *args, **kw):
    raise OSError(errno.EROFS, "Read-only file system", path)
os.mkdir = _mkdir
"""


@pytest.mark.parametrize("fault, words", [(FULL_DISK, "No space left"), (READ_ONLY, "Read-only")],
                         ids=["full disk", "read-only"])
def test_carry_onto_a_failing_disk_is_one_line_leaves_nothing_and_a_retry_works(repo, tmp_path, fault, words):
    sweep = _carry_sweep(tmp_path / "s")
    dest = tmp_path / "out" / "dest"
    r = _script(repo, "sweep_carry.py", sweep, dest, wrapper=fault)
    assert ".new" not in _one_line(r, 1, words)  # named as the user knows it, not by its temporary name
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []
    r = _script(repo, "sweep_carry.py", sweep, dest)
    assert r.returncode == 0 and "kept 7 files" in r.stdout, r.stderr


def test_carry_leaves_out_every_fe_draw_s_recordings_and_unfinished_vaes(repo, tmp_path):
    """A sweep over two feature-network draws: draw 1's activations (remade) and its VAE checkpoint, an
    unfinished VAE, stay out as draw 0's do; its finished files are kept."""
    sweep = _carry_sweep(tmp_path / "s")
    (sweep / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"].with_overrides(fe_draws=2))))
    vae1 = Path("fe_1/introspection/noise_0.00")
    for rel in (vae1 / "activations.npz", vae1 / "vae.ckpt", Path("fe_1/behaviours/noise_0.00/behaviours.pt")):
        (sweep / rel).parent.mkdir(parents=True, exist_ok=True)
        (sweep / rel).write_text("x")
    dest = tmp_path / "dest"
    r = _script(repo, "sweep_carry.py", sweep, dest)
    assert r.returncode == 0, r.stderr
    assert f"{vae1}/activations.npz" in r.stdout and not (dest / vae1 / "activations.npz").exists()
    assert not (dest / vae1 / "vae.ckpt").exists()
    assert (dest / "fe_1/behaviours/noise_0.00/behaviours.pt").exists()


# ----------------------------------------------------------------------------- which folders may be carried
def test_carry_refuses_a_dest_inside_the_sweep_and_a_sweep_inside_dest(repo, tmp_path):
    sweep = _carry_sweep(tmp_path / "s")
    before = _files(sweep)
    _one_line(_script(repo, "sweep_carry.py", sweep, sweep / "carry"), 2, "inside")
    _one_line(_script(repo, "sweep_carry.py", sweep, sweep / "runs" / "carry"), 2, "inside")
    assert _files(sweep) == before
    outer = tmp_path / "outer"
    inner = _carry_sweep(outer / "sweep")
    _one_line(_script(repo, "sweep_carry.py", inner, outer), 2)
    assert _files(outer) == {f"sweep/{f}" for f in before}


def test_carry_refuses_a_sweep_whose_lock_a_live_process_holds(repo, tmp_path):
    from introspect.locks import DirectoryLock

    sweep = _carry_sweep(tmp_path / "s")
    with DirectoryLock(sweep):
        r = _script(repo, "sweep_carry.py", sweep, tmp_path / "dest")
    _one_line(r, 2, "in use", f"pid {os.getpid()}")
    assert not (tmp_path / "dest").exists()


# ----------------------------------------------------------------------------- MUJOCO_GL is the user's setting
def test_an_unknown_mujoco_gl_is_bad_input_naming_the_variable_and_its_values(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    r = subprocess.run(CLI + ["expert", "--episodes", "1"], capture_output=True, text=True, timeout=120, env=env,
                       cwd=tmp_path)
    err = _one_line(r, 2, "MUJOCO_GL", "'bogus'", "egl", "osmesa")
    assert "internal error" not in err and list(tmp_path.iterdir()) == []


def test_render_with_a_mujoco_gl_that_does_not_render_is_bad_input(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "disable"}
    r = subprocess.run(CLI + ["render", "--out", str(tmp_path / "v.gif")], capture_output=True, text=True,
                       timeout=120, env=env)
    _one_line(r, 2, "MUJOCO_GL", "'disable'", "egl")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("gl", ["glfw", "osmesa"])
def test_render_where_the_gl_platform_is_missing_says_what_is_missing(tmp_path, gl):
    """glfw without a display, or osmesa without its library: one line naming what is missing and what to use
    instead (not an internal error with the half-built viewer's tracebacks). A machine that has it renders."""
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"} | {"MUJOCO_GL": gl}
    r = subprocess.run(CLI + ["render", "--out", str(tmp_path / "v.gif")], capture_output=True, text=True,
                       timeout=300, env=env)
    if r.returncode == 0:
        pytest.skip(f"MUJOCO_GL={gl} renders on this machine")
    err = _one_line(r, 2, f"MUJOCO_GL={gl}", "install it, or set MUJOCO_GL to", "egl")
    assert "internal error" not in err and "Traceback" not in r.stderr and list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- a failed job's fault is shown
def test_a_failed_video_job_s_fault_reaches_the_console_the_summary_and_the_report(tmp_path, monkeypatch,
                                                                                  capsys, jobs_here):
    from introspect.experiments import jobs
    from introspect.experiments.analysis.summary import SweepSummary
    from introspect.experiments.sweep import execute
    from introspect.experiments.sweep.plan import JobKind

    why = "cannot create an OpenGL context (libOSMesa.so.8 not found)"

    def broken_renderer(*args, **kwargs):
        raise RuntimeError(why)

    jobs_here(lambda job: job.kind is JobKind.VIDEO)
    monkeypatch.setattr(execute, "render_episode", broken_renderer)
    out = tmp_path / "smoke"
    small = {"train_behaviours": False, "exp3_seeds": 0, "exp2_variants": ("bbrl", "means"), "activation_episodes": 4,
             "vae_epochs": 1, "tsne_points": 60}  # the smoke sweep, cut down
    result = jobs.reproduce(jobs.SweepConfig(preset="smoke", workers=2, overrides=small), out, progress=False)
    assert "video" in result.failed
    assert why in result.failures["video"] and "RuntimeError" in result.failures["video"]
    assert why in capsys.readouterr().err
    data = json.loads((out / "summary.json").read_text())
    [job] = data["failed_jobs"]
    assert (job["key"], job["kind"], job["exception"], job["message"]) == ("video", "video", "RuntimeError", why)
    assert SweepSummary.from_json(data).failed_jobs[0].message == why
    assert why in (out / "report.md").read_text() and why in (out / "report.html").read_text()


@pytest.mark.parametrize("name", ["results-quick", "results-paper"])
def test_a_committed_summary_still_reads_and_a_healthy_one_has_no_failed_jobs(name):
    from introspect.experiments.analysis.summary import SweepSummary

    path = ROOT / "docs" / name / "summary.json"
    if not path.exists():
        pytest.skip(f"no {path}")
    data = json.loads(path.read_text())
    summary = SweepSummary.from_json(data)
    assert summary.failed_jobs is None and "failed_jobs" not in summary.to_json()


# ----------------------------------------------------------------------------- a killed Ray driver leaves nothing
RAY_DRIVER = """
import json, os, time
import ray
from introspect.experiments.sweep.launchers import _watcher
from introspect.experiments.sweep.launchers.ray import RayLauncher

def one():
    return 1

launcher = RayLauncher(None, 1)
assert ray.get(ray.remote(one).remote()) == 1
time.sleep(2)  # the agents are up
print(json.dumps(_watcher.descendants(_watcher.children_of(os.getpid()))), flush=True)
time.sleep(600)
"""


def test_a_ray_driver_killed_by_sigkill_leaves_no_process_of_its_instance(tmp_path):
    pytest.importorskip("ray")
    import select
    import signal
    import time

    from introspect.experiments.sweep.launchers import _watcher

    if not _watcher.processes():
        pytest.skip("no /proc: processes cannot be listed here")
    driver = subprocess.Popen([sys.executable, "-c", RAY_DRIVER], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True, cwd=tmp_path)
    procs: dict[int, int] = {}
    try:
        ready, _, _ = select.select([driver.stdout], [], [], 90)
        assert ready, "the driver did not start Ray"
        procs = {int(k): v for k, v in json.loads(driver.stdout.readline()).items()}
        names = set()
        for pid in _watcher.still_running(procs):
            with contextlib.suppress(OSError):
                names.add(Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace"))
        assert len(procs) >= 3 and any("DashboardAgent" in n for n in names), names
        driver.send_signal(signal.SIGKILL)
        driver.wait(10)
        deadline = time.time() + 15
        while _watcher.still_running(procs) and time.time() < deadline:
            time.sleep(0.2)
        assert not _watcher.still_running(procs)
    finally:
        if driver.poll() is None:
            driver.kill()
        _watcher.stop(procs, grace=1.0)  # whatever is left, so that a failure leaks nothing
