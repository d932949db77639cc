"""scripts/lineage_study.py: carrying finished runs to another machine, and the table's sentences, on
synthetic runs (the study itself is hours of training)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import lineage_study as ls
from introspect.errors import UsageError
from run_record import RUN_RECORD


def _finished_run(folder: Path, tag: str) -> None:
    folder.mkdir(parents=True)
    for name in RUN_RECORD:
        (folder / name).write_text(f"{tag} {name}\n")
    (folder / "checkpoint.pt").write_bytes(b"weights")


@pytest.fixture
def study(tmp_path, monkeypatch):
    monkeypatch.setattr(ls, "RUNS", tmp_path / "runs" / "lineage")
    monkeypatch.setattr(ls, "CARRIED", tmp_path / "carry" / "lineage")
    monkeypatch.setattr(ls, "DRAWS", tmp_path / "runs" / "lineage-draws")
    monkeypatch.setattr(ls, "CARRIED_DRAWS", tmp_path / "carry" / "lineage-draws")
    monkeypatch.setattr(ls, "ROOT", tmp_path)
    return tmp_path


def test_carry_keeps_the_finished_runs_records_and_run_copies_them_back(study):
    _finished_run(ls.RUNS / "a" / "seed_0", "a0")
    _finished_run(ls.RUNS / "g" / "seed_0", "g0")
    (ls.RUNS / "a" / "seed_1").mkdir()  # unfinished: no result.json
    (ls.RUNS / "a" / "seed_1" / "train.csv").write_text("half\n")
    (ls.RUNS / "a" / ls.FIXED_ORDER).write_text('{"success": 1.0}\n')
    for d, files in (("seed_0", ("behaviours.pt", ls.EVALUATION)), ("seed_1", ("behaviours.pt",))):
        (ls.DRAWS / d).mkdir(parents=True)
        for name in files:
            (ls.DRAWS / d / name).write_text(f"{d} {name}\n")
    ls.carry()
    assert sorted(p.name for p in ls.CARRIED_DRAWS.iterdir()) == ["seed_0"]  # evaluated draws only
    assert sorted(p.relative_to(ls.CARRIED).as_posix() for p in ls.CARRIED.rglob("*") if p.is_file()) == [
        "a/fixed_order.json", *(f"a/seed_0/{n}" for n in sorted(RUN_RECORD)),
        *(f"g/seed_0/{n}" for n in sorted(RUN_RECORD))]  # no checkpoint, nothing unfinished

    elsewhere = ls.RUNS.parent / "elsewhere"
    ls.RUNS.rename(elsewhere)
    ls.DRAWS.rename(ls.RUNS.parent / "elsewhere-draws")
    _finished_run(ls.RUNS / "g" / "seed_0", "ours")  # a run already here is never overwritten
    ls.restore()
    assert (ls.RUNS / "a" / "seed_0" / "result.json").read_text() == "a0 result.json\n"
    assert (ls.RUNS / "g" / "seed_0" / "result.json").read_text() == "ours result.json\n"
    assert (ls.RUNS / "a" / ls.FIXED_ORDER).read_text() == '{"success": 1.0}\n'
    assert (ls.DRAWS / "seed_0" / "behaviours.pt").read_text() == "seed_0 behaviours.pt\n"
    assert not list(ls.RUNS.rglob("*.part"))


def test_carry_with_nothing_finished_is_refused(study):
    with pytest.raises(UsageError, match="no finished run"):
        ls.carry()
    assert not ls.CARRIED.exists()


def _row(name: str, first: list[int | None]) -> ls.RowData:
    n = len(first)
    return ls.RowData(name, name, "beh", 1.0, list(range(n)), first, first, [2000] * n, [0.5] * 20, [0.5] * n)


def test_the_fisher_sentences_follow_their_numbers():
    g = _row("g", [500] * 20)
    a = _row("a", [None] * 18 + [1500, 1900])
    lines = ls.fisher_lines([g, a])
    against_g = next(line for line in lines if line.startswith("- **a** against **g**"))
    assert "2 of 20 against 20 of 20 learned" in against_g and "they differ" in against_g
    assert "log-rank" in against_g
    same = next(line for line in lines if line.startswith("- **g** against batch A"))
    assert "20 of 20 learned" in same and "cannot tell apart" in same
    fewer = next(line for line in lines if line.startswith("- **a** against batch A"))
    assert "fewer of ours learned" in fewer
    # a control row is tested against each row it names: cg against c (the same behaviours) and g
    c, cg = _row("c", [800] * 15 + [None] * 5), _row("cg", [900] * 14 + [None] * 6)
    lines = ls.fisher_lines([g, c, cg])
    assert [line.split(":")[0] for line in lines if " against **" in line] == [
        "- **c** against **g** (Gymnasium's env, the same MuJoCo)",
        "- **cg** against **c** (the same behaviours on the lineage env)",
        "- **cg** against **g** (Gymnasium's env, the same MuJoCo)"]
    assert "14 of 20 against 15 of 20" in next(line for line in lines if line.startswith("- **cg** against **c**"))


def test_the_median_time_to_learn_or_not_reached():
    assert ls.median_time_to_learn([100, 200, 300, None, None], 2000).startswith("300 [")
    assert ls.median_time_to_learn([None, None, 300], 2000) == "not reached by 2000"


def test_row_c_takes_a_lineage_draw_near_the_authors_ceiling_else_a_gymnasium_one(study, monkeypatch):
    draws = study / "runs" / "lineage-draws"
    monkeypatch.setattr(ls, "DRAWS", draws)
    c, b = ls.ROWS["c"], ls.ROWS["b"]
    assert c.behaviours() is None  # no draw evaluated yet
    for d, success in (("seed_0", 0.99), ("seed_1", 0.96)):
        (draws / d).mkdir(parents=True)
        (draws / d / ls.EVALUATION).write_text(f'{{"success": {success}}}\n')
    assert b.behaviours() == draws / "seed_0"
    assert c.behaviours() == ls.FALLBACK and c.flags()[-1] == "--cross-env" and "seed_4" in c.description()
    assert "--cross-env" not in b.flags() and "--cross-env" in c.command(0)
    (draws / "seed_2").mkdir()
    (draws / "seed_2" / ls.EVALUATION).write_text('{"success": 0.88}\n')
    assert c.behaviours() == draws / "seed_2" and "--cross-env" not in c.flags() and c.description() == c.what
    # cg, c's control, plays c's behaviours in Gymnasium's env: crossing envs only for a lineage draw
    cg = ls.ROWS["cg"]
    assert cg.behaviours() == draws / "seed_2" and cg.flags() == ("--cross-env",)
    (draws / "seed_2" / ls.EVALUATION).write_text('{"success": 0.99}\n')
    assert cg.behaviours() == ls.FALLBACK and cg.flags() == () and cg.description() == cg.what
    assert ls.ROWS["a"].flags() == (*ls.LINEAGE, "--cross-env")  # the shipped FE was cloned on Gymnasium's env


def test_the_draws_table_reports_every_draw_valid_or_not(study):
    diag = {"fc2_std_per_dim": 0.06, "fc2_mean_abs": 0.26, "greedy_variability": {"raw": 0.32, "centred": 0.52,
                                                                                  "standardised": 0.99}}
    for d, success in (("seed_0", 0.985), ("seed_3", 0.92)):
        (ls.DRAWS / d).mkdir(parents=True)
        (ls.DRAWS / d / ls.EVALUATION).write_text(f'{{"success": {success}}}\n')
    (ls.DRAWS / "seed_0" / "diagnostics.json").write_text(json.dumps(diag))
    rows = [line for line in ls.draws_table() if line.startswith("| seed_")]
    assert rows == ["| seed_0 | 0.985 | yes | 0.060 | 0.260 | 0.32 / 0.52 / 0.99 |",
                    "| seed_3 | 0.920 | no | — | — | — |"]  # not diagnosed yet: dashes, still listed
