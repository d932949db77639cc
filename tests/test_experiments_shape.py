"""The experiments stage's shape: small modules, no meaning read back from strings, one evaluation
schedule, a summary that reads back as itself."""

import ast
import gzip
import json
from pathlib import Path

import pytest

from introspect import experiments
from introspect.choreographer.config import ChoreographerConfig
from introspect.errors import UsageError
from introspect.experiments.analysis.results import DECISION_POINTS
from introspect.experiments.analysis.summary import (
    SCHEMA_VERSION,
    SweepSummary,
    ValueCurves,
    same_noise,
)
from introspect.experiments.sweep.engine import SweepConfig
from introspect.introspection.records import VaeHealth

SRC = Path(experiments.__file__).parent.parent
EXPERIMENTS = Path(experiments.__file__).parent
DOCS = Path(__file__).parent.parent / "docs"
# a quick-preset sweep's summary as the schema-1 code wrote it (MuJoCo 3.11.0, commit 25434fc): the verdicts
# and values below are pinned on it
COMMITTED_SUMMARY = Path(__file__).parent / "data" / "quick-summary-schema1.json.gz"
COMMITTED_SUMMARIES = sorted(DOCS.rglob("summary.json"))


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


SCHEMA_1_NOISE = "_schema1_noise"  # the one function that reads a noise level out of a string (schema 1's keys)


def _noise_parses(path: Path) -> list[str]:
    """Where a noise level is read out of a string, outside :data:`SCHEMA_1_NOISE`: ``float(k)`` or
    ``float(<...key...>)``, ``key=float``, or a string method given ``"noise_"``."""
    found = []
    tree = ast.parse(path.read_text())
    owners = {id(n) for f in ast.walk(tree) if isinstance(f, ast.FunctionDef) and f.name == SCHEMA_1_NOISE
              for n in ast.walk(f)}
    for node in ast.walk(tree):
        if id(node) in owners:
            continue
        if isinstance(node, ast.keyword) and node.arg == "key" and _text(node.value) == "float":
            found.append(ast.unparse(node))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "float" and node.args:
            arg = _text(node.args[0])
            if arg == "k" or "key" in arg:
                found.append(ast.unparse(node))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and any(
                isinstance(a, ast.Constant) and isinstance(a.value, str) and a.value.startswith("noise_")
                for a in node.args):
            found.append(ast.unparse(node))
    return found


@pytest.mark.parametrize("path", sorted(SRC.rglob("*.py")), ids=lambda p: str(p.relative_to(SRC)))
def test_no_noise_level_is_read_out_of_a_string_but_schema_1_keys(path):
    assert _noise_parses(path) == []


def test_the_noise_parse_check_finds_what_it_looks_for(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text('sorted(by_noise, key=float)\nfloat(k)\nfloat(noise_key)\nkey.replace("noise_", "")\n'
                   'def _schema1_noise(key):\n    return float(key.removeprefix("noise_"))\n')
    assert len(_noise_parses(bad)) == 4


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


def _schema1_keyed(records: list[dict], value: str | None = None) -> dict:
    """Schema 2's list of records per noise level as schema 1's dict, keyed as schema 1 spelled the level."""
    return {f"{r['noise']:g}": (r[value] if value else r) for r in records}


@pytest.mark.parametrize("path", [*COMMITTED_SUMMARIES, COMMITTED_SUMMARY],
                         ids=lambda p: str(p.relative_to(p.parents[1])))
def test_every_committed_summary_reads_as_this_schema_with_its_numbers(path):
    """A committed summary.json of schema 1 (noise levels as keys) reads as this schema's record, whose document
    reads back as itself and holds the same numbers, each noise level now a number in its record; one of
    schema 2 (no aggregate metrics) or 3 reads back as itself."""
    raw = path.read_bytes()
    doc = json.loads(gzip.decompress(raw) if path.suffix == ".gz" else raw)
    assert doc["schema_version"] in (1, 2, SCHEMA_VERSION)
    summary = SweepSummary.from_json(doc)
    new = summary.to_json()
    assert new["schema_version"] == SCHEMA_VERSION == 3
    assert SweepSummary.from_json(new) == summary and SweepSummary.from_json(json.loads(json.dumps(new))) == summary
    if doc["schema_version"] != 1:
        assert new == {**doc, "schema_version": SCHEMA_VERSION}
        return
    if doc.get("experiment3") is not None:
        blocks = new["experiment3"]["by_noise"]
        assert [b["noise"] for b in blocks] == sorted(b["noise"] for b in blocks) == new["experiment3"]["noise_levels"]
        assert _schema1_keyed(blocks) == doc["experiment3"]["by_noise"]
        assert {**new["experiment3"], "by_noise": None} == {**doc["experiment3"], "by_noise": None}
    if doc.get("vae") is not None:
        assert [h["noise"] for h in new["vae"]] == sorted(h["noise"] for h in new["vae"])
        assert _schema1_keyed(new["vae"], "health") == doc["vae"]
    assert "experiment2_extra_noise" not in doc  # else: compare it as experiment 3's blocks
    rest = ("schema_version", "experiment3", "vae")
    assert {k: v for k, v in new.items() if k not in rest} == {k: v for k, v in doc.items() if k not in rest}


def test_the_committed_summary_is_typed_all_the_way_down():
    summary = SweepSummary.from_json(json.loads(gzip.decompress(COMMITTED_SUMMARY.read_bytes())))
    assert summary.experiment2.variants["bbrl"].n_seeds == 3  # typed all the way down
    assert summary.experiment3.at(0.05).variants["means"].mean_success.n == 2
    assert summary.experiment3.at(0.1).noise == 0.1 and summary.experiment3.at(0.2) is None
    assert summary.vae_health_at(0.1).active_units == 13 and summary.experiment1.latent.knn_k == 5
    assert [h.noise for h in summary.vae] == [0.0, 0.05, 0.1]
    assert summary.sweep_cost.by_kind["vae"].count == 3
    assert summary.experiment2.variants["bbrl"].value_curves.window == 50
    # every record of the committed summary is typed: nothing left over in an open record
    assert summary.experiment1.other == {} and all(h.health.other == {} for h in summary.vae)


def test_a_schema_1_summary_reads_either_key_spelling_and_its_extra_noise_blocks():
    doc = json.loads(gzip.decompress(COMMITTED_SUMMARY.read_bytes()))
    blocks = doc["experiment3"]["by_noise"]
    older = {**doc, "vae": {f"noise_{k}": h for k, h in doc["vae"].items()},
             "experiment2_extra_noise": {"0.1": blocks["0.1"], "0.05": blocks["0.05"]}}
    summary, read = SweepSummary.from_json(older), SweepSummary.from_json(doc)
    assert summary.vae == read.vae and [h.noise for h in summary.vae] == [0.0, 0.05, 0.1]
    assert summary.experiment2_extra_noise == read.experiment3.by_noise  # sorted by each block's own noise
    assert SweepSummary.from_json(summary.to_json()) == summary
    with pytest.raises(ValueError, match="names no noise level"):
        SweepSummary.from_json({**doc, "vae": {"latest": doc["vae"]["0"]}})
    with pytest.raises(ValueError, match="schema_version 4"):
        SweepSummary.from_json({**doc, "schema_version": 4})
    with pytest.raises(ValueError, match="expected a list"):  # schema 2 holds no noise keys
        SweepSummary.from_json({**doc, "schema_version": 2})


def test_noise_levels_compare_within_a_tolerance():
    summary = SweepSummary.from_json(json.loads(gzip.decompress(COMMITTED_SUMMARY.read_bytes())))
    assert same_noise(0.1, 0.05 + 0.05) and not same_noise(0.1, 0.1001)
    assert summary.experiment3.at(0.05 + 0.05) is summary.experiment3.at(0.1) is not None
    assert summary.vae_health_at(1e-12) is summary.vae[0].health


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
    doc = json.loads(gzip.decompress(COMMITTED_SUMMARY.read_bytes()))
    doc["experiment2"]["variants"]["bbrl"]["surprise"] = 1
    with pytest.raises(ValueError, match="GroupSummary: unknown field"):
        SweepSummary.from_json(doc)


def test_a_sweep_config_checks_its_overrides_as_reproduce_does():
    """SweepConfig.validate() refuses what reproduce would refuse later: an unknown preset field, a bad size."""
    with pytest.raises(UsageError, match="unknown preset field.*exp3_seedz"):
        SweepConfig(overrides={"exp3_seedz": 0}).validate()
    with pytest.raises(UsageError, match="exp2_seeds must be positive"):
        SweepConfig(overrides={"exp2_seeds": -3}).validate()
    SweepConfig("smoke", overrides={"exp3_seeds": 0}).validate()  # a good one passes
