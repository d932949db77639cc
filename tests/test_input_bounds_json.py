"""Bounds on the JSON files commands read: every field of a ``reproduce --plan --rates`` bench file, and each
JSON file itself (bench file, preset.json: a regular file under its size bound, checked before it is read).
Bad input is one line and exit 2."""

from __future__ import annotations

import contextlib
import json
import math
import re
import resource
import shutil
import tempfile
import time
from pathlib import Path

import pytest
from conftest import cli_run, fifo, one_line, refused
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tests.test_projection import OLD_BENCH, OLD_SWEEP

from introspect.errors import UsageError
from introspect.experiments.bench.projection import MAX_BENCH_BYTES, Rates, project
from introspect.experiments.bench.result import MAX_RATE, MIN_RATE, BenchResult
from introspect.experiments.presets import PRESETS
from introspect.loading import MAX_JSON_BYTES, InputError, read_bounded_bytes, read_json

SMOKE = PRESETS["smoke"]  # 12 training episodes, an evaluation every 6


def plan_with(rates_file) -> tuple[int, str, str]:
    return cli_run("reproduce", "--preset", "smoke", "--plan", "--workers", "2", "--rates", rates_file, "--json")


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


# a rate of 0 (a division by zero) or NaN (a failed conversion): refused like any other bad rate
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
