"""One place per concept: the stages' import order, options declared once on the configs, the run
folder's rules, the activation vector."""

import argparse
import ast
import dataclasses
import json
import re
from pathlib import Path

import pytest
import torch

from introspect import cli
from introspect.errors import UsageError
from introspect.options import ConfigError, add_options, check_fields, config_from_args

SRC = Path(cli.__file__).parent
# The pipeline's stages, in order: a stage may import from an earlier one, never from a later one.
STAGES = ["env", "behaviours", "introspection", "choreographer", "monitor", "experiments"]
# below every stage
SHARED = {"errors", "fileio", "loading", "locks", "options", "protocol", "records", "rundir", "machine", "signals",
          "tblog", "lazy"}


ROOT = SRC.parent.parent
MAX_MODULE_LINES = 400  # a module that grows past this does more than one thing: split it by concept
MAX_TEST_LINES = 500  # a test file pins one contract: split it by the contract, not by history
CODE_FILES = sorted([*SRC.rglob("*.py"), *(ROOT / "scripts").glob("*.py")])
TEST_FILES = sorted((ROOT / "tests").glob("*.py"))


@pytest.mark.parametrize("path", CODE_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_is_over_400_lines(path):
    assert len(path.read_text().splitlines()) <= MAX_MODULE_LINES


@pytest.mark.parametrize("path", TEST_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_test_file_is_over_500_lines(path):
    assert len(path.read_text().splitlines()) <= MAX_TEST_LINES


def _imports(path: Path) -> set[str]:
    """The ``introspect.<name>`` packages/modules a file imports (at any depth of the file)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("introspect."):
            names.add(node.module.split(".")[1])
        elif isinstance(node, ast.ImportFrom) and node.module == "introspect":  # from introspect import rundir
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.Import):
            names |= {a.name.split(".")[1] for a in node.names if a.name.startswith("introspect.")}
    return names


def _level(name: str) -> int:
    if name in SHARED:
        return -1
    if name in STAGES:
        return STAGES.index(name)
    return len(STAGES)  # the CLI and the package's __init__: above everything


@pytest.mark.parametrize("path", sorted(SRC.rglob("*.py")), ids=lambda p: str(p.relative_to(SRC)))
def test_no_module_imports_from_a_later_stage(path):
    rel = path.relative_to(SRC)
    own = rel.parts[0] if len(rel.parts) > 1 else rel.stem
    later = sorted(n for n in _imports(path) if n != own and _level(n) > _level(own))
    assert not later, f"{rel} (stage {own}) imports from {later}"


# The experiments stage's wings, in the order a sweep flows: a wing imports only from earlier wings. The
# modules at the stage's top (presets, layout, video) come first; jobs.py, the entry points, composes them all.
WINGS = ["top", "sweep", "analysis", "bench", "jobs"]
EXPERIMENTS = SRC / "experiments"


def _wing(module: str) -> str:
    """The wing of ``introspect.experiments.<module...>`` (``sweep.plan`` -> sweep, ``presets`` -> top)."""
    first = module.split(".")[0]
    return first if first in WINGS else "top"


def _experiments_imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("introspect.experiments."):
            found.add(node.module.removeprefix("introspect.experiments."))
        elif isinstance(node, ast.ImportFrom) and node.module == "introspect.experiments":
            found |= {a.name for a in node.names}
    return found


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.rglob("*.py")), ids=lambda p: str(p.relative_to(EXPERIMENTS)))
def test_the_experiments_wings_import_only_earlier_wings(path):
    """The sweep engine knows nothing of the analysis or the bench; the analysis nothing of the bench."""
    rel = path.relative_to(EXPERIMENTS)
    own = "jobs" if rel.as_posix() == "jobs.py" else _wing(".".join(rel.with_suffix("").parts))
    later = sorted(m for m in _experiments_imports(path) if WINGS.index(_wing(m)) > WINGS.index(own))
    assert not later, f"experiments/{rel} ({own}) imports {later}"
    assert {p.name for p in EXPERIMENTS.iterdir() if p.is_dir() and p.name != "__pycache__"} == \
        set(WINGS) - {"top", "jobs"}


def test_every_stage_has_its_entry_point_module():
    for stage in STAGES:
        assert (SRC / stage / "jobs.py").is_file(), stage
    assert not (SRC / "pipeline_api.py").exists()
    for cmd in cli.COMMANDS.values():  # a command's options come from its stage's config module
        assert cmd.config is None or cmd.config.module.endswith(".config"), cmd.config
        assert cmd.config is None or (SRC / cmd.config.module.split(".")[1] / "config.py").is_file(), cmd.config
    called = {n.module for n in ast.walk(ast.parse(Path(cli.__file__).read_text()))
              if isinstance(n, ast.ImportFrom) and n.module and n.module.count(".") >= 2}
    assert all(m.endswith((".jobs", ".config")) for m in called), called  # what it runs, and what it parses


def _configs():
    return {name: cmd.config_class() for name, cmd in cli.COMMANDS.items() if cmd.config is not None}


@pytest.mark.parametrize("command", sorted(_configs()))
def test_the_command_line_defaults_are_the_configs(command):
    """Parsing a command with only its required arguments gives the config's own defaults: an option's
    default lives on its config field and nowhere else."""
    cmd = cli.COMMANDS[command]
    config_cls = cmd.config_class()
    p = argparse.ArgumentParser()
    add_options(p, config_cls, required=cmd.required)
    required = {f: "bbrl" for f in cmd.required}
    args = p.parse_args([x for f, v in required.items() for x in ("--" + f.replace("_", "-"), v)])
    assert config_from_args(config_cls, args) == config_cls(**required)
    flags = {a.dest for a in p._actions}
    shown = [f.name for f in dataclasses.fields(config_cls) if f.metadata.get("cli", True)]
    assert set(shown) <= flags  # every field meant for the command line is on it


def test_check_fields_names_the_field_and_the_cli_its_flag(capsys):
    from introspect.choreographer.config import ChoreographerConfig

    with pytest.raises(ConfigError) as err:
        ChoreographerConfig(eval_episodes=0).validate()
    assert err.value.field == "eval_episodes" and "eval_episodes" in str(err.value)
    with pytest.raises(ConfigError, match="max_grad_norm"):
        check_fields(ChoreographerConfig(max_grad_norm=float("inf")))
    assert isinstance(err.value, UsageError)
    assert cli.main(["train-choreographer", "--out", "/nonexistent/x", "--variant", "bbrl", "--eval-episodes",
                     "0"]) == 2
    line = capsys.readouterr().err.strip()
    assert line.splitlines() == [line] and "--eval-episodes must be positive, got 0" in line
    assert cli.main(["train-choreographer", "--out", "/nonexistent/x", "--variant", "bbrl", "--episodes", "10",
                     "--eval-every", "20"]) == 2
    assert "--eval-every (20) is larger than --episodes (10)" in capsys.readouterr().err  # both fields as flags
    assert isinstance(err.value, ValueError)  # a bad value, for library callers too


def test_a_bool_field_is_a_switch_named_by_its_flag():
    from introspect.introspection.config import VAEConfig

    p = argparse.ArgumentParser()
    add_options(p, VAEConfig)
    assert config_from_args(VAEConfig, p.parse_args([])).standardize is True
    assert config_from_args(VAEConfig, p.parse_args(["--no-standardize"])).standardize is False
    assert not any(a.dest == "latent" for a in p._actions)  # cli=False: the architecture's, not an option


# ----------------------------------------------------------------------------- the run folder
def test_run_folder_contract(tmp_path):
    from introspect.rundir import CONFIG_FILE, MACHINE_KEY, RunDir

    run = RunDir(tmp_path / "r", "test run")
    identity = {"a": 1, "b": "x"}
    assert not run.is_complete(identity)  # missing: a fresh start
    assert run.run(identity, lambda: "trained") == "trained"  # nothing written by run() itself but the lock
    run.start(identity, {"cpu": "here"})
    assert json.loads((run.path / CONFIG_FILE).read_text())[MACHINE_KEY] == {"cpu": "here"}
    assert not run.is_complete(identity)  # no done marker yet
    run.save_checkpoint({"episode": 3})
    assert run.load_checkpoint(["episode"]) == {"episode": 3}
    run.finish({"final": 0.5})
    assert run.is_complete(identity) and run.read_result() == {"final": 0.5}
    assert run.run(identity, lambda: "again") is None  # complete: never run again
    assert not run.checkpoint.exists()
    with pytest.raises(UsageError, match=r"different run \(differs in b\)"):
        run.is_complete({"a": 1, "b": "y"})
    note = run.fail("boom")
    assert note.read_text() == "boom\n"
    run.clear_failure()
    assert not note.exists()


def test_a_folder_of_other_files_is_refused_a_failure_note_is_not(tmp_path):
    from introspect.rundir import FAILED_FILE, RunDir

    (tmp_path / "f").mkdir()
    (tmp_path / "f" / FAILED_FILE).write_text("an earlier crash\n")
    assert not RunDir(tmp_path / "f", "test run").is_complete({})
    (tmp_path / "f" / "notes.txt").write_text("precious")
    with pytest.raises(UsageError, match="holds no test run"):
        RunDir(tmp_path / "f", "test run").is_complete({})
    (tmp_path / "file").write_text("")
    with pytest.raises(UsageError, match="not a folder"):
        RunDir(tmp_path / "file", "test run").is_complete({})


# ----------------------------------------------------------------------------- the activation vector
def test_the_recorded_activation_vector_is_the_policys_fc1_and_fc2():
    """What the recorder stores (fc1 ⊕ fc2 after the ELU) is what the readouts feed the encoder."""
    from introspect.behaviours.io import load_behaviours
    from introspect.behaviours.networks import ACTIVATION_DIM, FEATURE_ACTIVATION, FEATURE_LAYERS, FrozenPolicy
    from introspect.introspection.recorder import ActivationRecorder

    net = load_behaviours()
    x = torch.randn(7, net.fc1.in_features, generator=torch.Generator().manual_seed(0))
    with ActivationRecorder(net, list(FEATURE_LAYERS), point="post", activation=FEATURE_ACTIVATION,
                            accumulate=True) as rec:
        with torch.no_grad():
            net.features(x)
        recorded = rec.activations()
    assert recorded.shape == (7, ACTIVATION_DIM)
    policy = FrozenPolicy(net)
    for i in range(len(x)):
        fc1, fc2 = policy.feature_layers(x[i])
        torch.testing.assert_close(recorded[i], torch.cat([fc1, fc2]), rtol=1e-6, atol=1e-6)
    with torch.no_grad():
        torch.testing.assert_close(recorded, torch.cat(net.feature_layers(x), dim=-1), rtol=1e-6, atol=1e-6)


def test_every_noqa_says_why():
    """A lint rule silenced on one line says why beside it ("# noqa: E402 -- after ..."): no bare noqa."""
    repo = SRC.parents[1]
    bare = re.compile(r"#\s*noqa(:\s*[A-Z0-9, ]+)?\s*$")
    found = [f"{p.relative_to(repo)}:{i}" for folder in ("src", "tests", "scripts", "examples")
             for p in sorted((repo / folder).rglob("*.py"))
             for i, line in enumerate(p.read_text().splitlines(), 1) if bare.search(line)]
    assert not found, found


def test_the_report_lays_out_a_judgement_and_computes_none():
    """summary -> judgement (analysis/claims.py) -> document: no module of the report imports the claims."""
    for path in sorted((SRC / "experiments" / "analysis" / "report").glob("*.py")):
        modules = {n.module for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.ImportFrom)}
        assert "introspect.experiments.analysis.claims" not in modules, path.name
