"""Every runnable script in ``scripts/`` keeps the command line's contract: a bad argument or a bad input is
one line on stderr and exit 2, never a traceback (scripts/script_main.py: ``Parser`` and ``run_main``)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"
STDLIB_ONLY = {"making_of.py"}  # read by the docs build and the word test: no package import, its own one line
MAIN = re.compile(r'^if __name__ == "__main__":', re.M)
RUNNABLE = sorted(p.name for p in SCRIPTS.glob("*.py") if MAIN.search(p.read_text()))


def _run(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)


def _refused(r: subprocess.CompletedProcess, prog: str, *needles: str) -> None:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), r.stderr
    assert "Traceback" not in r.stderr and not r.stdout.strip()
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_every_runnable_script_ends_through_the_shared_runner():
    for name in RUNNABLE:
        text = (SCRIPTS / name).read_text()
        if name not in STDLIB_ONLY:
            assert "sys.exit(run_main(" in text, f"{name} does not end through script_main.run_main"
        assert "argparse.ArgumentParser(" not in text, f"{name}: use script_main.Parser (one-line errors)"


@pytest.mark.parametrize("name", [n for n in RUNNABLE if n not in STDLIB_ONLY])
def test_an_unknown_option_is_one_line_and_exit_2(name):
    r = _run(str(SCRIPTS / name), "--no-such-option")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.parametrize(("args", "needles"), [
    (("fe_contrast.py", "/nonexistent"), ("/nonexistent",)),
    (("fe_contrast.py", "/etc/passwd"), ("/etc/passwd", "not a valid")),
    (("fe_headline.py", "/nonexistent", "--commit", "HEAD"), ("/nonexistent",)),
    (("lockstep_agreement.py", "--episodes", "-1"), ("--episodes", "positive")),
    (("lockstep_agreement.py", "--noise", "nan"), ("--noise", "[0, 1]")),
    (("profile_hot_path.py", "--variant", "bogus"), ("--variant", "bogus")),
    (("sweep_identity.py",), ("usage",)),
], ids=lambda v: " ".join(v) if isinstance(v, tuple) and v and v[0].endswith(".py") else "")
def test_bad_input_is_named_in_one_line(args, needles):
    _refused(_run(str(SCRIPTS / args[0]), *args[1:]), args[0], *needles)
