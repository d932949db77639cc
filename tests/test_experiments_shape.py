"""The experiments stage's shape: small modules, no meaning read back from strings, one evaluation
schedule, a summary that reads back as itself."""

import ast
import json
from pathlib import Path

import pytest

from introspect import experiments
from introspect.choreographer.config import ChoreographerConfig
from introspect.experiments.analysis.results import DECISION_POINTS
from introspect.experiments.analysis.summary import SweepSummary, ValueCurves
from introspect.introspection.records import VaeHealth

SRC = Path(experiments.__file__).parent.parent
EXPERIMENTS = Path(experiments.__file__).parent
MAX_LINES = 400
COMMITTED_SUMMARY = Path(__file__).parent.parent / "docs" / "results-quick" / "summary.json"


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.rglob("*.py")), ids=lambda p: str(p.relative_to(EXPERIMENTS)))
def test_no_experiments_module_is_over_400_lines(path):
    assert len(path.read_text().splitlines()) <= MAX_LINES


def _text(node: ast.AST) -> str:
    return ast.unparse(node).lower()


def _string_parses(path: Path) -> list[str]:
    """Calls that read a meaning back out of a job key or an error message: ``<key>.split(...)``, and
    ``<key | error | reason | message>.startswith(...)`` or ``"..." in <error | reason>``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            receiver, method = _text(node.func.value), node.func.attr
            if method in ("split", "rsplit", "partition") and "key" in receiver:
                found.append(ast.unparse(node))
            if method in ("startswith", "endswith") and any(w in receiver for w in ("key", "error", "reason", "msg")):
                found.append(ast.unparse(node))
        if isinstance(node, ast.Compare) and any(isinstance(op, (ast.In, ast.NotIn)) for op in node.ops):
            if isinstance(node.left, ast.Constant) and isinstance(node.left.value, str) and any(
                    w in _text(c) for c in node.comparators for w in ("error", "reason")):
                found.append(ast.unparse(node))
    return found


@pytest.mark.parametrize("path", sorted(SRC.rglob("*.py")), ids=lambda p: str(p.relative_to(SRC)))
def test_nothing_parses_a_job_key_or_an_error_message(path):
    assert _string_parses(path) == []


def test_the_string_parse_check_finds_what_it_looks_for(tmp_path):
    """The check above can fail: each of these would be caught."""
    bad = tmp_path / "bad.py"
    bad.write_text('int(job.key.split("/")[1][3:])\nkey.startswith("runs/")\n'
                   'error.startswith(("MachineFault",))\n"incomplete" in reason\n')
    assert len(_string_parses(bad)) == 4


def _eval_every_arithmetic(path: Path) -> list[str]:
    """Where ``eval_every`` is computed with (``%``, ``//``, or a ``range``), outside the one function that owns it."""
    found = []
    tree = ast.parse(path.read_text())
    owners = {id(n) for f in ast.walk(tree) if isinstance(f, ast.FunctionDef) and f.name == "evaluation_points"
              for n in ast.walk(f)}
    for node in ast.walk(tree):
        if id(node) in owners or "eval_every" not in ast.unparse(node):
            continue
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Mod, ast.FloorDiv)):
            found.append(ast.unparse(node))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "range":
            found.append(ast.unparse(node))
    return found


def test_the_evaluation_schedule_is_spelled_in_one_function():
    spelled = {str(p.relative_to(SRC)): hits for p in sorted(SRC.rglob("*.py")) if (hits := _eval_every_arithmetic(p))}
    assert spelled == {}
    assert ChoreographerConfig(episodes=250, eval_every=100).evaluation_points() == [100, 200, 250]
    assert ChoreographerConfig(episodes=200, eval_every=100).evaluation_points() == [100, 200]


def test_the_committed_summary_reads_back_as_itself():
    doc = json.loads(COMMITTED_SUMMARY.read_text())
    summary = SweepSummary.from_json(doc)
    assert summary.to_json() == doc
    assert SweepSummary.from_json(summary.to_json()) == summary
    assert summary.experiment2.variants["bbrl"].n_seeds == 3  # typed all the way down
    assert summary.experiment3.by_noise["0.05"].variants["means"].mean_success.n == 2
    assert summary.vae["0.1"].active_units == 13 and summary.experiment1.latent.knn_k == 5
    assert summary.sweep_cost.by_kind["vae"].count == 3
    assert summary.experiment2.variants["bbrl"].value_curves.window == 50
    # every record of the committed summary is typed: nothing left over in an open record
    assert summary.experiment1.other == {} and all(h.other == {} for h in summary.vae.values())


def test_an_open_record_keeps_what_it_does_not_know():
    """A VAE health (written by another module, which may grow) keeps unknown keys and nulls as read."""
    doc = {"active_units": 2, "latent": 50, "recon_r2": None, "surprise": [1, 2]}
    h = VaeHealth.from_json(doc)
    assert h.active_units == 2 and h.recon_r2 is None and h.collapsed is None
    assert h.to_json() == doc
    assert VaeHealth().to_json() == {}  # what was not recorded is not written


def test_value_curves_hold_every_decision_point():
    curves = ValueCurves(50, [1], **{d: [float(i)] for i, d in enumerate(DECISION_POINTS)})
    assert [curves.at(d) for d in DECISION_POINTS] == [[0.0], [1.0], [2.0]]


def test_a_summary_with_an_unknown_field_is_refused():
    doc = json.loads(COMMITTED_SUMMARY.read_text())
    doc["experiment2"]["variants"]["bbrl"]["surprise"] = 1
    with pytest.raises(ValueError, match="GroupSummary: unknown field"):
        SweepSummary.from_json(doc)
