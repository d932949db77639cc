"""Every bound an option declares is the bound its code needs: each command runs with every option that has a
lower bound at that bound, and finishes (exit 0). A bound added to a config without a run here fails the
coverage test, so the table grows with the options."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from conftest import cli_run

from introspect.cli import COMMANDS
from introspect.experiments.presets import PRESETS

# Per command: the arguments it needs besides its bounded options ({d}: a folder the earlier rows wrote in),
# and the bounded options' flags at their lows. The rows run in order: later rows read what earlier ones made.
RUNS: list[tuple[str, list[str], dict[str, str]]] = [
    ("expert", [], {"episodes": "1", "seed": "0", "noise": "0"}),
    ("evaluate-behaviours", [], {"episodes": "1", "seed": "0", "noise": "0"}),
    ("train-behaviours", ["--out", "{d}/behaviours"], {"episodes": "1 1 1", "checkpoint_every": "1", "seed": "0",
                                                         "noise": "0"}),
    ("train-behaviours", ["--init", "{d}/behaviours", "--out", "{d}/continued"], {"episodes": "0 1 0"}),  # 0: skip
    ("collect-activations", ["--out", "{d}/one.npz"], {"episodes": "1", "seed": "0", "noise": "0"}),
    ("collect-activations", ["--out", "{d}/acts.npz", "--episodes", "6"], {}),  # a VAE splits 2+ episodes
    ("train-vae", ["--data", "{d}/acts.npz", "--out", "{d}/vae.pt"],
     {"batch_size": "1", "epochs": "1", "val_fraction": "0.01", "std_floor": "0.001", "seed": "0"}),
    ("tsne", ["--data", "{d}/acts.npz", "--vae", "{d}/vae.pt", "--out", "{d}/tsne.png"],
     {"seed": "0", "max_points": "10"}),
    ("train-choreographer", ["--variant", "bbrl", "--out", "{d}/run"],
     {"episodes": "1", "eval_every": "1", "eval_episodes": "1", "seed": "0", "noise": "0", "gamma": "0",
      "tau": "0", "value_coef": "0", "entropy_coef": "0", "fc2_gain": "1e-6"}),
    ("fe-diagnostics", [], {"episodes": "2", "inits": "1", "fixed_order_episodes": "0", "sequence_episodes": "0",
                            "seed": "0"}),
    ("monitor", ["--vae", "{d}/vae.pt", "--out", "{d}/m0"], {"episodes": "1", "noise": "0", "seed": "0"}),
    ("predict-state", ["{d}/m0", "--out", "{d}/tables"], {"folds": "2", "seed": "0"}),
    ("render", ["--run", "{d}/run", "--out", "{d}/run.gif"], {"episode": "0"}),
    ("bench", ["--no-sweep"], {"episodes": "1", "process_episodes": "0", "sweep_workers": "1"}),
    ("reproduce", ["--preset-file", "{d}/smoke_every_1.json", "--out", "{d}/sweep"],  # evaluates every episode
     {"workers": "1", "seeds": "1", "episodes": "1", "eval_episodes": "1"}),
]


def _bounded(command: str) -> set[str]:
    """The options of ``command`` that declare a lower bound."""
    config = COMMANDS[command].config
    fields = dataclasses.fields(config.load()) if config is not None else ()
    return {f.name for f in fields if f.metadata.get("low") is not None and f.metadata.get("cli", True)}


def _flag(command: str, field: str) -> str:
    config = COMMANDS[command].config
    assert config is not None
    f = next(f for f in dataclasses.fields(config.load()) if f.name == field)
    return f.metadata.get("flag") or "--" + field.replace("_", "-")


def test_every_declared_lower_bound_is_run():
    for command in COMMANDS:
        at_low = set().union(*(set(lows) for c, _, lows in RUNS if c == command))
        assert at_low == _bounded(command), command


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("minimums")
    # the smoke preset evaluating every episode, so that one training episode is a run it can evaluate
    smoke = dataclasses.replace(PRESETS["smoke"], name="smoke-every-1", eval_every=1)
    (d / "smoke_every_1.json").write_text(json.dumps(dataclasses.asdict(smoke)))
    return d


@pytest.mark.parametrize("row", range(len(RUNS)), ids=[f"{c}-{i}" for i, (c, _, _) in enumerate(RUNS)])
def test_each_command_runs_at_its_declared_minimums(folder, row):
    command, args, lows = RUNS[row]
    argv = [command, *(a.format(d=folder) for a in args)]
    for field, value in lows.items():
        argv += [_flag(command, field), *value.split()]
    code, _, err = cli_run(*argv)
    assert code == 0, (argv, err[-1500:])
