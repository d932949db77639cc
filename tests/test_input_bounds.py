"""Bounds on what the commands read: every cell of a run's ``train.csv`` and ``eval.csv``, every field of a
``reproduce --plan --rates`` bench file, and the files themselves (regular files under a size bound, checked
before they are read). Bad input is one line and exit 2; a bad run is listed as failed, with its file and its
reason, and the report is built from the others."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import resource
import shutil
import tempfile
import threading
import time
from dataclasses import asdict
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tests.test_projection import OLD_BENCH, OLD_SWEEP
from tests.test_safety import one_line, refused

from introspect import cli
from introspect.choreographer.records import EVAL_HEADER, TRAIN_HEADER, RunResult
from introspect.errors import UsageError
from introspect.experiments.analysis import results
from introspect.experiments.analysis.results import VALUE_BOUND, RunLoadError, load_run
from introspect.experiments.bench.projection import MAX_BENCH_BYTES, Rates, project
from introspect.experiments.bench.result import MAX_RATE, MIN_RATE, BenchResult
from introspect.experiments.presets import PRESETS
from introspect.loading import MAX_JSON_BYTES, InputError, read_bounded_bytes, read_json
from introspect.options import MAX_EPISODES

SMOKE = PRESETS["smoke"]  # 12 training episodes, an evaluation every 6


# ----------------------------------------------------------------------------- helpers
def cli_run(*args) -> tuple[int, str, str]:
    """The CLI in this process: exit status, stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = cli.main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def plan_with(rates_file) -> tuple[int, str, str]:
    return cli_run("reproduce", "--preset", "smoke", "--plan", "--workers", "2", "--rates", rates_file, "--json")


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


@contextlib.contextmanager
def fifo(path: Path):
    """A FIFO at ``path``. Yields a list that is non-empty once anything opened the FIFO to read it (and so
    would wait on it for ever): the watcher then opens and closes it for writing, so that the reader gets
    an end of file and the test ends either way."""
    os.mkfifo(path)
    opened: list[bool] = []
    stop = threading.Event()

    def watch():
        while not stop.is_set():
            try:
                fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)  # ENXIO while no reader has it open
            except OSError:
                stop.wait(0.01)
                continue
            opened.append(True)
            os.close(fd)
            stop.wait(0.01)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    try:
        yield opened
    finally:
        stop.set()
        thread.join()


@contextlib.contextmanager
def memory_cap(extra: int = 512 << 20):
    """At most ``extra`` more bytes of address space for this process while active: a read that does not stop
    (``/dev/zero``) ends in a MemoryError, never in the machine's memory running out."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/status") as f:
        vm = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmSize:"))
    cap = vm + extra if hard == resource.RLIM_INFINITY else min(vm + extra, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def bench_file(path: Path, doc) -> Path:
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return path


def good_bench() -> dict:
    return json.loads(json.dumps({**OLD_BENCH, "sweep": OLD_SWEEP}))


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


# ----------------------------------------------------------------------------- the rates of --rates
IMPOSSIBLE_RATES = [
    ("physics_steps_per_s", -5), ("physics_steps_per_s", math.inf), ("physics_steps_per_s", 1e-300),
    ("physics_steps_per_s", True), ("physics_steps_per_s", "1049.2"), ("physics_steps_per_s", MAX_RATE * 10),
    ("choreographer_bbrl.steps_per_s", -5.0), ("choreographer_means_logvar.steps_per_s", math.inf),
    ("evaluation_means_logvar.steps_per_s", 1e-300), ("recording.steps_per_s", True),
    ("behaviour_cloning.steps_per_s", None), ("env_step.ratio_to_physics", -1), ("env_step.ratio_to_physics", math.nan),
    ("episodes_per_measure", 2.5), ("episodes_per_measure", True), ("episodes_per_measure", 0),
    ("two_processes.cores", 0), ("two_processes.per_process", [673.4, -1]), ("two_processes.speedup_vs_one", "fast"),
    ("projection.paper", -1), ("projection.workers", 1.5), ("whole_process_bbrl.same_work", 1),
    ("sweep.wall_s", math.inf), ("sweep.failed", [3]), ("sweep", "error"),
]
# a rate of 0 divided by zero, NaN failed in a conversion: each was an internal error
ZERO_AND_NAN = [("physics_steps_per_s", 0), ("recording.steps_per_s", 0), ("choreographer_bbrl.steps_per_s", 0.0),
                ("evaluation_means_logvar.steps_per_s", math.nan), ("behaviour_cloning.steps_per_s", math.nan)]


def _set(doc: dict, key: str, value) -> dict:
    doc = json.loads(json.dumps(doc))
    *outer, last = key.split(".")
    inner = doc
    for k in outer:
        inner = inner[k]
    inner[last] = value
    return doc


@pytest.mark.parametrize("key, value", IMPOSSIBLE_RATES)
def test_an_impossible_bench_value_is_refused_naming_its_field(tmp_path, key, value):
    path = bench_file(tmp_path / "bench.json", _set(good_bench(), key, value))
    line = refused(plan_with(path)[::2], 2, "not the output of a recent `introspect bench --json`")
    assert f"{key} must be" in line or f"{key}[1] must be" in line or f"{key}[0] must be" in line, line
    assert str(path) in line
    with pytest.raises(ValueError, match=re.escape(key)):
        BenchResult.from_json(_set(good_bench(), key, value))


@pytest.mark.parametrize("key, value", ZERO_AND_NAN)
def test_a_zero_or_nan_rate_is_one_line_and_exit_2(tmp_path, key, value):
    path = bench_file(tmp_path / "bench.json", _set(good_bench(), key, value))
    line = refused(plan_with(path)[::2], 2, key)
    assert f"from {MIN_RATE:g} to {MAX_RATE:g}" in line


def test_rates_are_finite_positive_numbers():
    good = dict(physics=1000.0, cloning=500.0, recording=800.0, training_bbrl=900.0, training_vae=600.0,
                evaluation=950.0, source="test")
    assert project(SMOKE, 2, Rates(**good)).wall_seconds > 0
    for name, value, error in [("physics", -5.0, ValueError), ("cloning", 0.0, ValueError),
                               ("training_vae", math.inf, ValueError), ("evaluation", math.nan, ValueError),
                               ("recording", 1e-300, ValueError), ("training_bbrl", True, TypeError),
                               ("evaluation", "950", TypeError)]:
        with pytest.raises(error, match=f"Rates.{name} must be"):
            Rates(**{**good, name: value})


@pytest.mark.parametrize("text", ["[" * 100_000, '{"env_step": ' + "[" * 100_000, "{" * 50_000, "NaN", '"x"', "",
                                  "\x00\xff", "{\"episodes_per_measure\": 1" + "0" * 5000 + "}"])
def test_rates_documents_that_are_no_bench_result_are_one_line_and_exit_2(tmp_path, text):
    path = tmp_path / "bench.json"
    path.write_bytes(text.encode("latin-1"))
    refused(plan_with(path)[::2], 2, "--rates")


# ----------------------------------------------------------------------------- the files read
def test_rates_from_dev_zero_is_refused_before_it_is_read(tmp_path):
    plan_with(tmp_path / "missing.json")  # the command's imports, before the cap
    with memory_cap():
        got = plan_with("/dev/zero")
    line = refused(got[::2], 2, "--rates: cannot read /dev/zero")
    assert "a device, not a regular file" in line


def test_rates_from_a_fifo_is_refused_without_waiting_on_it(tmp_path):
    with fifo(tmp_path / "bench.json") as opened:
        t = time.time()
        got = plan_with(tmp_path / "bench.json")
    assert not opened, "the FIFO was opened to be read"
    line = refused(got[::2], 2, "a FIFO, not a regular file")
    assert time.time() - t < 5, line


def test_rates_from_too_large_a_file_or_a_folder(tmp_path):
    padded = json.dumps(good_bench()) + " " * MAX_BENCH_BYTES
    line = refused(plan_with(bench_file(tmp_path / "big.json", padded))[::2], 2, "--rates: cannot read")
    assert f"more than the {MAX_BENCH_BYTES:,}" in line
    refused(plan_with(tmp_path)[::2], 2, "a folder, not a regular file")
    code, out, err = plan_with(bench_file(tmp_path / "bench.json", good_bench()))
    assert code == 0 and json.loads(out)["rates"]["source"] == str(tmp_path / "bench.json"), err


def test_a_preset_that_is_a_device_or_a_fifo_or_too_large_is_refused(tmp_path):
    """The sweep folder's preset.json (every JSON input goes through the same reader)."""
    root = tmp_path / "sweep"
    root.mkdir()
    cli_run("report", root)  # the command's imports (it holds no preset yet), before the cap
    (root / "preset.json").symlink_to("/dev/zero")
    with memory_cap():
        got = cli_run("report", root)
    refused(got[::2], 2, "a device, not a regular file")
    (root / "preset.json").unlink()
    with fifo(root / "preset.json") as opened:
        got = cli_run("report", root)
    assert not opened, "the FIFO was opened to be read"
    refused(got[::2], 2, "a FIFO, not a regular file")
    (root / "preset.json").unlink()
    with open(root / "preset.json", "wb") as f:
        f.truncate(MAX_JSON_BYTES + 1)  # sparse: nothing is written
    refused(cli_run("report", root)[::2], 2, f"more than the {MAX_JSON_BYTES:,}")
    assert {p.name for p in root.iterdir()} <= {"preset.json", ".lock"}  # nothing written (the lock is kept)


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


def test_the_bounded_reader(tmp_path):
    (tmp_path / "a.json").write_text('{"a": 1}')
    assert read_json(tmp_path / "a.json", "record") == {"a": 1}
    assert read_bounded_bytes(tmp_path / "a.json", "record", 8) == b'{"a": 1}'
    for path, limit, says in [(tmp_path / "a.json", 7, "holds 8 bytes, more than the 7 it may"),
                              (tmp_path / "missing", 10, "record not found"), (tmp_path, 10, "a folder"),
                              (Path("/dev/zero"), 10, "a device"), (tmp_path / "a.json" / "x", 10, "not found")]:
        with pytest.raises(InputError, match=says):
            read_bounded_bytes(path, "record", limit)
    (tmp_path / "deep.json").write_text("[" * 100_000)
    with pytest.raises(UsageError, match="record .* is not valid JSON"):
        read_json(tmp_path / "deep.json", "record")


# ----------------------------------------------------------------------------- fuzz
def _paths(doc, prefix=()):
    for k, v in doc.items():
        yield (*prefix, k)
        if isinstance(v, dict):
            yield from _paths(v, (*prefix, k))
        elif isinstance(v, list):
            yield from ((*prefix, k, i) for i in range(len(v)))


BENCH_PATHS = sorted(set(_paths(good_bench())) | {("surprise",), ("env_step", "surprise")}, key=str)
RATE_PATHS = [("physics_steps_per_s",), ("behaviour_cloning", "steps_per_s"), ("recording", "steps_per_s"),
              ("choreographer_bbrl", "steps_per_s"), ("choreographer_means_logvar", "steps_per_s"),
              ("evaluation_means_logvar", "steps_per_s")]  # the rates a projection divides by
ANY_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-10**400, max_value=10**400) | st.floats()
    | st.text(max_size=8) | st.sampled_from([0, -5, 1e-300, 1e300, MIN_RATE, MAX_RATE, MAX_RATE * 2, "1000", 1000]),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=6)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(RATE_PATHS) | st.sampled_from(BENCH_PATHS), value=ANY_JSON, delete=st.booleans(),
       whole=st.integers(0, 9))
def test_fuzz_rates_document(path, value, delete, whole):
    """Any JSON value in any field of a bench file, a field left out, or another document: the plan is
    projected (exit 0) or refused with one line (exit 2); never exit 1, never a wait."""
    doc = good_bench()
    if whole == 0:
        doc = value
    else:
        inner = doc
        for k in path[:-1]:
            inner = inner[k]
        if delete and isinstance(inner, dict):
            inner.pop(path[-1], None)
        else:
            inner[path[-1]] = value
    root = Path(tempfile.mkdtemp(prefix="introspect-fuzz-rates-"))
    try:
        t = time.time()
        code, out, err = plan_with(bench_file(root / "bench.json", doc))
        assert code in (0, 2), (path, value, code, err)
        if code == 2:
            one_line(err, "--rates")
        else:
            rates = json.loads(out)["rates"]
            assert all(MIN_RATE <= v <= MAX_RATE for k, v in rates.items() if k != "source"), rates
        assert time.time() - t < 5, (path, value)
    finally:
        shutil.rmtree(root, ignore_errors=True)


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
