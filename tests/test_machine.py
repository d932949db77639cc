import json
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from introspect import machine
from introspect.machine import LOCAL_CHANGES, NOT_A_CHECKOUT, Software, cpu_model, git_commit, machine_info, software

KEYS = {"cpu", "cpu_capability", "aten_cpu_capability", "machine", "system", "cores", "usable_cores", "python",
        "torch", "mujoco", "numpy"}


def test_machine_info_has_every_key_and_is_json(monkeypatch):
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    info = machine_info()
    assert KEYS <= set(info)
    assert json.loads(json.dumps(info)) == info
    assert info["torch"] == torch.__version__ and info["numpy"] == np.__version__
    assert info["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["aten_cpu_capability"] is None
    assert info["python"] == platform.python_version() and info["cpu"]
    assert info["mujoco"]


def test_forced_capability_is_recorded(monkeypatch):
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "default")
    assert machine_info()["aten_cpu_capability"] == "default"


def test_cpu_model_on_x86_and_arm64_linux(tmp_path):
    x86 = tmp_path / "x86"
    x86.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) Processor\n\n"
                   "processor\t: 1\nmodel name\t: Intel(R) Xeon(R) Processor\n")
    assert cpu_model(str(x86)) == "Intel(R) Xeon(R) Processor"
    arm = tmp_path / "arm"
    arm.write_text("processor\t: 0\nBogoMIPS\t: 50.00\nCPU implementer\t: 0x41\nCPU part\t: 0xd0c\n")
    assert cpu_model(str(arm)).endswith("(implementer 0x41, part 0xd0c)")
    assert cpu_model(str(tmp_path / "absent"))  # no /proc/cpuinfo: platform's answer, never empty


def _git(root: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(root), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                          capture_output=True, text=True, check=True).stdout.strip()


def test_the_commit_is_that_of_the_checkout_the_package_runs_from(tmp_path):
    repo = tmp_path / "repo"
    package = repo / "src" / "introspect"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    assert git_commit(package) == NOT_A_CHECKOUT  # a src layout, but no repository
    _git(repo, "init", "-q")
    assert git_commit(package) == NOT_A_CHECKOUT  # a repository with no commit yet
    _git(repo, "add", ".")
    _git(repo, "commit", "-q", "-m", "x")
    head = _git(repo, "rev-parse", "HEAD")
    assert git_commit(package) == head
    (package / "__init__.py").write_text("changed = True\n")
    assert git_commit(package) == head + LOCAL_CHANGES
    # an installed copy inside some other repository (a venv in a project) is not that repository's commit
    installed = repo / ".venv" / "lib" / "site-packages" / "introspect"
    installed.mkdir(parents=True)
    assert git_commit(installed) == NOT_A_CHECKOUT


def test_version_prints_the_version_and_this_checkouts_commit():
    r = subprocess.run([sys.executable, "-m", "introspect.cli", "--version"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    found = software()
    assert r.stdout == f"{found}\n" and r.stdout.startswith(f"introspect {found.version} (")
    package = Path(machine.__file__).resolve().parent
    if (package.parent.parent / ".git").exists():
        assert _git(package.parent.parent, "rev-parse", "HEAD") in r.stdout
    else:
        assert NOT_A_CHECKOUT in r.stdout
    assert Software.from_json(json.loads(json.dumps(found.to_json()))) == found
