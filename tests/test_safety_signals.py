"""Stopping a command: SIGTERM or Ctrl-C at any moment, start-up included, ends it with one line and exit
128 + the signal, never a traceback; reproduce stops its workers before it releases its lock."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import CLI, SRC, run_cli

from introspect.errors import UsageError
from introspect.locks import DirectoryLock


# ----------------------------------------------------------------------------- reproduce and its workers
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


# ----------------------------------------------------------------------------- Ctrl-C during start-up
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
    """CPython's own start-up (site, the standard streams), or the pip-made wrapper still importing
    ``_introspect_entry`` before its handlers are in place: the few ms before any line of ours can run,
    which no Python code can cover. Every frame of the traceback is then importlib's own, the wrapper's
    import line, or that module's body up to its handlers."""
    lines = [ln.strip() for ln in err.strip().splitlines()]
    if (returncode == -signal.SIGINT and not err) or err.startswith("Fatal Python error: init_"):
        return True  # killed at once, or during the interpreter's initialisation (which runs no code of ours)
    if lines[-1:] != ["KeyboardInterrupt"]:
        return False
    frames = [(ln, lines[i + 1] if i + 1 < len(lines) else "") for i, ln in enumerate(lines) if ln.startswith('File "')]
    return bool(frames) and all(_not_ours_yet(frame, code) for frame, code in frames)


def _not_ours_yet(frame: str, code: str) -> bool:
    if frame.startswith('File "<frozen '):
        return True
    if frame.startswith(f'File "{CONSOLE_SCRIPT}"'):
        return code == "from _introspect_entry import main"
    return "_introspect_entry.py" in frame and (frame.endswith("in <module>") or frame.endswith("in _hold"))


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
    """A handful of moments on an unloaded machine (the slow test: 20 x 2 loads)."""
    outcomes = _ctrl_c_at([0.02, 0.1, 0.3, 0.8, 1.5], scratch, loaded=False)
    assert any(rc == 130 for _, rc in outcomes)


@pytest.mark.slow
@pytest.mark.parametrize("loaded", [False, True])
def test_ctrl_c_at_twenty_moments_of_startup(scratch, loaded):
    outcomes = _ctrl_c_at([0.01 + 0.15 * k for k in range(20)], scratch, loaded=loaded)
    assert any(rc == 130 for _, rc in outcomes)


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


def test_an_interrupted_command_that_keeps_nothing_says_to_start_over():
    """bench, expert, evaluate-behaviours and fe-diagnostics measure and print: nothing to resume."""
    from introspect.cli import COMMANDS
    from introspect.cli_arguments import again_hint

    for command in ("bench", "expert", "evaluate-behaviours", "fe-diagnostics"):
        assert again_hint(COMMANDS[command]) == "nothing was kept: run it again to start over"
    for command in ("reproduce", "train-behaviours", "train-vae", "train-choreographer"):
        assert again_hint(COMMANDS[command], " (kept)") == "run the same command again to resume (kept)"
    assert again_hint(None).startswith("run the same command again")  # no command named yet
