"""scripts/fe_study.py: which FEs the study runs, and the statistics its table reports."""

import importlib
import json
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture()
def fe_study(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))
    for name in ("fe_study", "fe_draws"):
        sys.modules.pop(name, None)
    module = importlib.import_module("fe_study")
    monkeypatch.setattr(module, "DRAWS", tmp_path / "fe-draws")
    monkeypatch.setattr(module, "COMMITTED_DRAWS", tmp_path / "committed-draws")
    monkeypatch.setattr(module, "RUNS", tmp_path / "fe-study")
    return module


def _diagnose(root: Path, name: str, raw: float, success: float = 0.99) -> None:
    (root / name).mkdir(parents=True, exist_ok=True)
    doc = {"greedy_variability": {"raw": raw, "centred": 0.5, "standardised": 1.0}, "fixed_order_success": success}
    (root / name / "diagnostics.json").write_text(json.dumps(doc))


def test_the_plan_waits_for_every_draw_then_takes_the_valid_extremes(fe_study):
    root = fe_study.DRAWS
    for name in ("shipped", "approach_10000"):
        _diagnose(root, name, 0.37)
    rows, missing = fe_study.plan()
    assert [r.name for r in rows] == ["shipped", "approach_10000"] and len(missing) == len(fe_study.CANDIDATES)
    metrics = {"seed_1": 0.30, "seed_2": 0.45, "seed_3": 0.90, "seed_4": 0.38, "seed_5": 0.41, "seed_6": 0.36,
               "converged": 0.33}
    for name, raw in metrics.items():
        # seed_3 has the highest metric but is not valid (fixed order below 0.95): it is not chosen
        _diagnose(root, name, raw, success=0.90 if name == "seed_3" else 0.98)
    rows, missing = fe_study.plan()
    assert not missing
    chosen = {r.name: r.draw for r in rows}
    assert chosen == {"shipped": "shipped", "approach_10000": "approach_10000", "highest": "seed_2",
                      "lowest": "seed_1", "converged": "converged"}  # valid, and neither extreme: its own row
    _diagnose(root, "converged", 0.20)  # now the lowest: no row of its own
    assert {r.name: r.draw for r in fe_study.plan()[0]} == {"shipped": "shipped", "approach_10000": "approach_10000",
                                                           "highest": "seed_2", "lowest": "converged"}
    assert fe_study.FeRow("x", "shipped", "").behaviours == fe_study.SHIPPED
    command = rows[2].command(7)
    assert command[command.index("--seed") + 1] == "7" and command[command.index("--behaviours") + 1].endswith(
        "seed_2")


def test_clopper_pearson_is_the_exact_binomial_interval(fe_study):
    lo, hi = fe_study.clopper_pearson(5, 10)
    assert lo == pytest.approx(0.1871, abs=1e-4) and hi == pytest.approx(0.8129, abs=1e-4)
    lo, hi = fe_study.clopper_pearson(20, 20)
    assert hi == 1.0 and lo == pytest.approx(0.8316, abs=1e-4)


def _result(fe_study, name: str, draw: str, learned: int, n: int = 20, mean: float = 0.3):
    row = fe_study.FeRow(name, draw, "")
    return fe_study.RowResult(row, list(range(n)), learned, [], {}, (mean, mean - 0.1, mean + 0.1), (0, 0, 0),
                              [None] * n, 2000)


def test_the_across_fe_tests_report_what_their_numbers_say(fe_study):
    for name, raw in (("shipped", 0.37), ("approach_10000", 0.40), ("seed_2", 0.45), ("seed_1", 0.30)):
        _diagnose(fe_study.DRAWS, name, raw)
    results = [_result(fe_study, "shipped", "shipped", 10, mean=0.30),
               _result(fe_study, "approach_10000", "approach_10000", 14, mean=0.40),
               _result(fe_study, "highest", "seed_2", 19, mean=0.60),
               _result(fe_study, "lowest", "seed_1", 3, mean=0.10)]
    text = "\n".join(fe_study.tests(results))
    # the metric orders the learn rates perfectly: rho = +1, and with 4 FEs the exact p is 2 of 24 orders
    assert "ρ = +1.00, p = 0.083" in text
    # 3/20 against 19/20 is far beyond binomial noise
    assert "χ² test of homogeneity" in text and "3 degrees of freedom" in text
    assert "19/20 against 3/20 learned" in text
    same = [_result(fe_study, n, d, 20) for n, d in (("shipped", "shipped"), ("lowest", "seed_1"))]
    assert "no spread to test" in "\n".join(fe_study.tests(same))


def test_the_table_without_runs_leaves_the_measured_tables_and_exits_2(fe_study, tmp_path, monkeypatch, capsys):
    """A clone has no runs/: the table must not replace the page's finished rows with "not run yet"."""
    doc = tmp_path / "baseline.md"
    doc.write_text((SCRIPTS.parent / "docs" / "baseline.md").read_text())
    before = doc.read_bytes()
    monkeypatch.setattr(fe_study, "DOC", doc)
    with pytest.raises(SystemExit) as stop:
        fe_study.table(["HEAD"])
    assert stop.value.code == 2 and "nothing written" in capsys.readouterr().err
    assert doc.read_bytes() == before
    with pytest.raises(SystemExit) as stop:
        fe_study.table(["HEAD", "not-a-commit"])
    assert stop.value.code == 2 and "is not a commit" in capsys.readouterr().err


def test_a_section_is_replaced_only_by_one_with_as_many_rows(tmp_path):
    sys.path.insert(0, str(SCRIPTS))
    from doc_section import table_rows, write_section

    doc, header = tmp_path / "page.md", "| row | what |"
    write_section(doc, "<!-- s -->", "<!-- e -->", ["# T", header + " n |", "|---|---|---|", "| a | x | 1 |",
                                                   "| b | y | 2 |", "", "after"], header)
    assert table_rows(doc.read_text(), header) == 2
    with pytest.raises(SystemExit):
        write_section(doc, "<!-- s -->", "<!-- e -->", [header + " n |", "|---|---|---|", "| a | x | 1 |"], header)
    assert table_rows(doc.read_text(), header) == 2
    write_section(doc, "<!-- s -->", "<!-- e -->", [header + " n |", "|---|---|---|", "| a | x | 3 |",
                                                   "| b | y | 4 |", "| c | z | 5 |"], header)
    assert table_rows(doc.read_text(), header) == 3 and doc.read_text().count("<!-- s -->") == 1
