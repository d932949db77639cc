"""Bounds on a run's train.csv and eval.csv: every cell and episode number within its bound, each file a regular
file under its size bound. A bad run is listed as failed, with its file and its reason; the report is built
from the others."""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
import tempfile
from dataclasses import asdict
from pathlib import Path

import pytest
from conftest import cli_run, fifo
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from introspect.choreographer.records import EVAL_HEADER, TRAIN_HEADER, RunResult
from introspect.experiments.analysis import results
from introspect.experiments.analysis.results import VALUE_BOUND, RunLoadError, load_run
from introspect.experiments.presets import PRESETS
from introspect.options import MAX_EPISODES

SMOKE = PRESETS["smoke"]  # 12 training episodes, an evaluation every 6


def _write_csv(path: Path, header: list[str], rows: list[list[str]]) -> None:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([header, *rows])
    path.write_text(buf.getvalue())


def train_rows(episodes: int = SMOKE.episodes) -> list[list[str]]:
    """Rows as a run writes them: reward, success, the critic's values (empty where a decision point was not
    reached), the heads chosen."""
    rows = []
    for e in range(1, episodes + 1):
        reached = 1 + e % 3
        values = [f"{0.1 * e:.6g}", f"{-0.05 * e:.6g}", f"{0.02 * e:.6g}"]
        rows.append([str(e), str(2 * reached - 3), str(int(reached == 3 and e % 2 == 0)),
                     *(v if k < reached else "" for k, v in enumerate(values)),
                     "-".join(str((e + k) % 3) for k in range(reached))])
    return rows


def eval_rows(episodes: int = SMOKE.episodes, every: int = SMOKE.eval_every) -> list[list[str]]:
    points = sorted(set(range(every, episodes + 1, every)) | {episodes})
    return [[str(e), f"{min(1.0, e / episodes):.6g}"] for e in points]


def write_run(folder: Path, train: list[list[str]] | None = None, evals: list[list[str]] | None = None) -> Path:
    """A run folder holding only its CSVs (not a train-choreographer folder: no config.json)."""
    folder.mkdir(parents=True)
    _write_csv(folder / "eval.csv", EVAL_HEADER, eval_rows() if evals is None else evals)
    _write_csv(folder / "train.csv", TRAIN_HEADER, train_rows() if train is None else train)
    return folder


def with_cell(rows: list[list[str]], header: list[str], row: int, column: str, cell: str) -> list[list[str]]:
    rows = [list(r) for r in rows]
    rows[row][header.index(column)] = cell
    return rows


def summarize(*folders: Path):
    from introspect.experiments.analysis.summarize import summarize_sweep

    return summarize_sweep({(2, 0.0, "bbrl"): [str(f) for f in folders]}, n_resamples=20)


def smoke_sweep(root: Path, edit=None) -> dict[str, Path]:
    """A sweep folder of the smoke preset holding two finished runs of experiment 2 (bbrl and bbrl_scaled, seed
    0), each the run the preset asks for there; ``edit(variant, folder)`` may then spoil one."""
    from introspect.experiments.layout import RunKey
    from introspect.experiments.sweep.plan import plan

    root.mkdir(parents=True, exist_ok=True)
    (root / "preset.json").write_text(json.dumps(asdict(SMOKE)))
    jobs = {j.output_dir: j for j in plan(SMOKE).jobs}
    runs = {}
    for variant in ("bbrl", "bbrl_scaled"):
        rel = RunKey(2, 0.0, variant, 0).folder
        folder = write_run(root / rel)
        (folder / "config.json").write_text(json.dumps(jobs[rel].spec.identity()))
        final = float(eval_rows()[-1][1])
        (folder / "result.json").write_text(json.dumps(RunResult(variant, 0, 0.0, SMOKE.episodes, final,
                                                                 str(folder)).to_json()))
        runs[variant] = folder
        if edit is not None:
            edit(variant, folder)
    return runs


def numbers(obj):
    """Every number in a JSON document."""
    if isinstance(obj, dict):
        for v in obj.values():
            yield from numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def check_curves(summary) -> None:
    """The summary is JSON without NaN or inf, and its training curves are within the cells' bounds."""
    doc = summary.to_json()
    json.dumps(doc, allow_nan=False)
    block = doc["experiment2"]
    if block is None:
        return
    for group in block["variants"].values():
        curves = group["train_curves"]
        assert all(0 <= x <= 1 for x in numbers(curves["success"])), curves["success"]
        assert all(abs(x) <= VALUE_BOUND for x in numbers(curves["reward"])), curves["reward"]
        for point in ("approach", "grasp", "retract"):
            assert all(abs(x) <= VALUE_BOUND for x in numbers(group["value_curves"][point])), group["value_curves"]
        assert all(0 <= x <= 1 for x in numbers(group["success_mean"]))


# ----------------------------------------------------------------------------- train.csv's values
@pytest.mark.parametrize("column, cell", [
    ("success", "7"), ("success", "-0.5"), ("success", "nan"), ("success", ""),
    ("reward", "inf"), ("reward", "nan"), ("reward", "1e308"), ("reward", "-1e7"), ("reward", ""),
    ("value_approach", "1e308"), ("value_grasp", "-inf"), ("value_approach", "NaN"), ("value_retract", "x"),
    ("behaviours", "0-7"), ("behaviours", "approach"), ("behaviours", "0-1-2-0"),
])
def test_an_out_of_range_train_csv_cell_fails_its_run_with_the_file_and_the_reason(tmp_path, column, cell):
    good = write_run(tmp_path / "good")
    bad = write_run(tmp_path / "bad", train=with_cell(train_rows(), TRAIN_HEADER, 4, column, cell))
    s = summarize(good, bad)
    assert (s.n_runs.used, s.n_runs.failed) == (1, 1)
    (failed,) = s.failed
    assert failed.run_dir == str(bad) and not failed.incomplete  # like a bad eval.csv: failed, with its reason
    assert f"{bad / 'train.csv'}: line 6: {column} must be" in failed.reason, failed.reason
    assert (repr(cell) if cell else "an empty cell") in failed.reason
    assert len(failed.reason.splitlines()) == 1
    check_curves(s)
    alone = summarize(good).to_json()
    assert s.to_json()["experiment2"] == alone["experiment2"]  # the good run's numbers, untouched by the bad one


@pytest.mark.parametrize("column, cell", [("success", "7"), ("success", "inf"), ("success", "")])
def test_an_out_of_range_eval_csv_cell_fails_its_run_the_same_way(tmp_path, column, cell):
    good = write_run(tmp_path / "good")
    bad = write_run(tmp_path / "bad", evals=with_cell(eval_rows(), EVAL_HEADER, 0, column, cell))
    s = summarize(good, bad)
    assert (s.n_runs.used, s.n_runs.failed) == (1, 1)
    assert f"{bad / 'eval.csv'}: line 2: {column} must be a fraction from 0 to 1" in s.failed[0].reason


def test_cells_a_run_writes_are_read_as_before(tmp_path):
    """Every kind of cell train-choreographer writes (``%.6g`` numbers, empty values, fewer choices) reads as
    the number it holds; a value beyond the bound does not."""
    rows = with_cell(train_rows(), TRAIN_HEADER, 0, "value_approach", "1.23457e-05")
    rows = with_cell(rows, TRAIN_HEADER, 1, "reward", "-3")
    rows = with_cell(rows, TRAIN_HEADER, 2, "value_grasp", "-999999.5")
    run = load_run(write_run(tmp_path / "run", train=rows))
    assert run.train_values[0, 0] == 1.23457e-05 and run.train_reward[1] == -3.0
    assert run.train_values[2, 1] == -999999.5 and math.isnan(run.train_values[0, 2])
    assert run.train_behaviours[:3] == ["1-2", "2-0-1", "0"]
    assert run.train_episodes.tolist() == list(range(1, 13)) and run.eval_episodes.tolist() == [6, 12]
    too_big = with_cell(rows, TRAIN_HEADER, 2, "value_grasp", "1.5e+06")
    with pytest.raises(RunLoadError, match=r"line 4: value_grasp must be a number from -1e\+06 to 1e\+06, "
                                           r"got '1\.5e\+06'"):
        load_run(write_run(tmp_path / "big", train=too_big))


# ----------------------------------------------------------------------------- episode numbers
@pytest.mark.parametrize("name", ["eval.csv", "train.csv"])
@pytest.mark.parametrize("cell", ["nan", "inf", "-inf", "1e20", "-1", "2.5", "", f"{MAX_EPISODES + 1}", "1e400"])
def test_a_bad_episode_number_fails_that_run_only(tmp_path, name, cell):
    good = write_run(tmp_path / "good")
    if name == "eval.csv":
        bad = write_run(tmp_path / "bad", evals=with_cell(eval_rows(), EVAL_HEADER, 0, "episode", cell))
    else:
        bad = write_run(tmp_path / "bad", train=with_cell(train_rows(), TRAIN_HEADER, 3, "episode", cell))
    s = summarize(good, bad)
    assert (s.n_runs.used, s.n_runs.failed) == (1, 1)
    line = 2 if name == "eval.csv" else 5
    assert f"{bad / name}: line {line}: episode must be a whole number from 0 to {MAX_EPISODES:,}" \
        in s.failed[0].reason
    check_curves(s)


@pytest.mark.parametrize("name, row, cell", [("eval.csv", 0, "nan"), ("train.csv", 3, "1e20")])
def test_report_lists_a_run_with_a_bad_episode_as_failed_and_builds_from_the_rest(tmp_path, name, row, cell):
    header = EVAL_HEADER if name == "eval.csv" else TRAIN_HEADER

    def spoil(variant, folder):
        if variant == "bbrl_scaled":
            rows = eval_rows() if name == "eval.csv" else train_rows()
            _write_csv(folder / name, header, with_cell(rows, header, row, "episode", cell))

    root = tmp_path / "sweep"
    runs = smoke_sweep(root, spoil)
    code, _, err = cli_run("report", root, "--json")
    assert code == 0, err
    summary = json.loads((root / "summary.json").read_text())
    rel = str(runs["bbrl_scaled"].relative_to(root))
    failed = {f["run_dir"]: f["reason"] for f in summary["failed"]}
    assert summary["n_runs"]["used"] == 1 and str(runs["bbrl"].relative_to(root)) not in failed  # the others
    assert f"{rel}/{name}: line {row + 2}: episode must be a whole number" in failed[rel]
    assert (root / "report.md").is_file() and rel in (root / "report.md").read_text()


# ----------------------------------------------------------------------------- the files of a run
def test_a_failed_file_that_is_a_fifo_is_not_waited_on(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    with fifo(run_dir / "FAILED") as opened:
        problem = results.run_failure(run_dir)
    assert not opened and "a FIFO, not a regular file" in problem.reason


def test_a_run_csv_must_be_a_regular_file_under_its_bound(tmp_path, monkeypatch):
    run_dir = write_run(tmp_path / "run")
    monkeypatch.setattr(results, "MAX_CSV_BYTES", 200)
    with pytest.raises(RunLoadError, match=r"train\.csv holds \d+ bytes, more than the 200"):
        load_run(run_dir)
    monkeypatch.undo()
    (run_dir / "train.csv").unlink()
    with fifo(run_dir / "train.csv") as opened, pytest.raises(RunLoadError, match="a FIFO, not a regular file"):
        load_run(run_dir)
    assert not opened


# ----------------------------------------------------------------------------- fuzz
CELLS = st.one_of(
    st.sampled_from(["", " ", "nan", "NaN", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e20", "1e400", "7", "-1",
                     "2.5", "0", "1", "1.0", "-0", "0.5", "1e6", "1000001", "\u0663", "1_0", "0x10", "True", "0-1-2",
                     "0-1-2-0", "3", "0--1", "\x00", "a,b", '"', "\n", "0-1\n2", "12", str(MAX_EPISODES),
                     str(MAX_EPISODES + 1)]),
    st.floats().map(repr), st.floats().map(lambda x: f"{x:.6g}"), st.integers(-10**30, 10**30).map(str),
    st.text(st.characters(blacklist_categories=("Cs",)), max_size=12))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(["eval.csv", "train.csv"]), data=st.data(), cell=CELLS)
def test_fuzz_run_csvs(name, data, cell):
    """Any text in any cell of either CSV: the run is used, with every number within its bounds, or it is listed
    as failed with its file and its reason; the other run is used either way and nothing raises."""
    header, rows = (EVAL_HEADER, eval_rows()) if name == "eval.csv" else (TRAIN_HEADER, train_rows())
    column = data.draw(st.sampled_from(header))
    row = data.draw(st.integers(0, len(rows) - 1))
    root = Path(tempfile.mkdtemp(prefix="introspect-fuzz-csv-"))
    try:
        good = write_run(root / "good")
        spoiled = with_cell(rows, header, row, column, cell)
        bad = write_run(root / "bad", **({"evals": spoiled} if name == "eval.csv" else {"train": spoiled}))
        s = summarize(good, bad)
        failed = {Path(f.run_dir).name: f.reason for f in s.failed}
        assert "good" not in failed
        if "bad" in failed:
            assert str(bad / name) in failed["bad"] and len(failed["bad"].splitlines()) == 1, failed["bad"]
        else:
            run = load_run(bad)
            for episodes in (run.eval_episodes, run.train_episodes):
                assert all(0 <= e <= MAX_EPISODES for e in episodes.tolist())
            assert all(0 <= x <= 1 for x in [*run.eval_success.tolist(), *run.train_success.tolist()])
            assert all(abs(x) <= VALUE_BOUND for x in run.train_reward.tolist())
            assert all(math.isnan(x) or abs(x) <= VALUE_BOUND for x in run.train_values.ravel().tolist())
        check_curves(s)
    finally:
        shutil.rmtree(root, ignore_errors=True)
