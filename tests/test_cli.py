"""The command-line contract: --help, --json, exit 2 on bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "introspect.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600
    )


def test_help_lists_commands():
    r = run_cli("--help")
    assert r.returncode == 0
    for name in ["expert", "train-behaviours", "evaluate-behaviours", "collect-activations", "train-vae", "tsne",
                 "train-choreographer", "fe-diagnostics", "monitor", "predict-state", "reproduce", "report", "render",
                 "bench"]:
        assert name in r.stdout


def test_expert_json_last_line():
    r = run_cli("expert", "--episodes", "3", "--seed", "0", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["episodes"] == 3 and 0.0 <= out["success"] <= 1.0


@pytest.mark.parametrize(
    "args",
    [["expert", "--episodes", "-1"], ["expert", "--episodes", "0"], ["expert", "--noise", "1.5"],
     ["expert", "--seed", "x"], ["nope"]],
)
def test_bad_arguments_exit_2_one_line(args):
    r = run_cli(*args)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_bench_reports_every_measurement_and_replays_the_same_work():
    """Tiny budgets: checks what bench measures and that its whole-process replay is the same run,
    not how fast anything is (speed targets live in the bench's numbers, not in tests)."""
    r = run_cli("bench", "--episodes", "2", "--process-episodes", "3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    from introspect.choreographer import PAPER_VARIANTS as variants  # the bench's (the control trains as bbrl)
    from introspect.experiments.bench.result import BenchResult, format_bench

    for name in ["env_step", "behaviour_cloning"] + [f"choreographer_{v}" for v in variants]:
        assert out[name]["steps_per_s"] > 0 and out[name]["ratio_to_physics"] > 0
    whole = out["whole_process_bbrl"]
    assert whole["same_work"] is True
    assert whole["episodes_run"] == 3 + 100  # 3 training episodes, one evaluation of 100
    assert 0 < whole["physics_s"] < whole["wall_s"]
    assert out["two_processes"]["per_process"][0] > 0
    for v in variants:  # the lockstep evaluation, beside the training
        assert out[f"evaluation_{v}"]["ratio_to_own_physics"] > 0
    p = out["projection"]  # reproduce --plan at the rates just measured: the smoke preset is the smallest
    assert p["workers"] >= 1 and 0 < p["smoke"] < p["quick"] < p["paper"]
    result = BenchResult.from_json(out)  # the document reads back as the typed result it was written from
    assert result.to_json() == out and result.training["means"].steps_per_s == out["choreographer_means"]["steps_per_s"]
    table = format_bench(result)  # what `introspect bench` prints without --json
    assert all(f"choreographer_{v} " in table for v in variants) and "whole train-choreographer process" in table
    assert "projected reproduce wall time" in table
    assert run_cli("bench", "--process-episodes", "-1").returncode == 2


@pytest.mark.parametrize("args, says", [
    (("--lr", "0"), "--lr must be more than 0"),
    (("--max-grad-norm", "0"), "--max-grad-norm must be more than 0"),
    (("--value-coef", "1e30"), "--value-coef 1e+30 is more than the limit"),
    (("--entropy-coef", "1e30"), "--entropy-coef 1e+30 is more than the limit"),
    (("--episodes", "\u0663"), "invalid int value"),  # an Arabic-Indic three
    (("--lr", "1_0"), "invalid float value"),
    (("--fc2-gain", "2", "--variant", "means"), "diagnostic of the bbrl readout"),
])
def test_values_that_cannot_train_are_refused(tmp_path, args, says):
    """Issue 26: bounds refuse what cannot train; only ASCII decimals parse as numbers; nothing is written."""
    r = run_cli("train-choreographer", "--variant", "bbrl", "--out", str(tmp_path / "run"), *args)
    assert r.returncode == 2 and says in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("command", [
    ("train-choreographer", "--variant", "bbrl", "--out", "{pkg}/behaviours/weights/noise_0.05"),
    ("train-behaviours", "--out", "{pkg}/behaviours/weights/noise_0.10"),
    ("collect-activations", "--episodes", "2", "--out", "{pkg}/acts.npz"),
])
def test_outputs_inside_the_installed_package_are_refused(command):
    """Issue 26: a new noise_* folder among the shipped weights could be taken for shipped behaviours."""
    import introspect

    pkg = Path(introspect.__file__).resolve().parent
    before = sorted(p.name for p in pkg.rglob("*") if "__pycache__" not in p.parts)
    r = run_cli(*[a.format(pkg=pkg) for a in command])
    assert r.returncode == 2 and "inside the installed introspect package" in r.stderr.strip().splitlines()[-1]
    assert sorted(p.name for p in pkg.rglob("*") if "__pycache__" not in p.parts) == before


def test_the_error_is_the_last_line_even_with_a_progress_bar_open(monkeypatch, capsys, tmp_path):
    """Issue 26: a failure mid-run (here a full disk) with a bar drawn: the bar is closed first."""
    import errno

    from tqdm import tqdm

    import introspect.choreographer.jobs as jobs
    from introspect import cli

    def fails(*args, **kwargs):
        bar = tqdm(total=10, desc="bbrl s0")
        bar.update(3)
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "run" / "train.csv"))

    monkeypatch.setattr(jobs, "run_choreographer", fails)
    status = cli.main(["train-choreographer", "--variant", "bbrl", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert status == 1
    assert err.endswith("\n") and "No space left" in err.strip().splitlines()[-1]
    assert "bbrl s0" not in err.strip().splitlines()[-1]
    assert not list(getattr(tqdm, "_instances", []))  # nothing left to redraw at exit
