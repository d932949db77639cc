"""The command-line contract: --help, --json, exit 2 on bad input."""

import json
import subprocess
import sys

import pytest


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "introspect.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600
    )


def test_help_lists_commands():
    r = run_cli("--help")
    assert r.returncode == 0
    for name in ["expert", "train-behaviours", "evaluate-behaviours", "collect-activations", "train-vae", "tsne",
                 "train-choreographer", "reproduce", "report", "render", "bench"]:
        assert name in r.stdout


def test_expert_json_last_line():
    r = run_cli("expert", "--episodes", "3", "--seed", "0", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["episodes"] == 3 and 0.0 <= out["success"] <= 1.0


@pytest.mark.parametrize(
    "args",
    [["expert", "--episodes", "-1"], ["expert", "--episodes", "0"], ["expert", "--noise", "1.5"], ["expert", "--seed", "x"], ["nope"]],
)
def test_bad_arguments_exit_2_one_line(args):
    r = run_cli(*args)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
