"""A sweep folder's report is built only from whole runs of its preset: a truncated run, a config.json other than
the planned run's or an unreadable run folder is listed as failed. A bad or mismatched preset.json is one line."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import asdict, fields
from pathlib import Path

from conftest import ROOT, _as_nobody, copy_run, main, one_line, refused, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st


# ----------------------------------------------------------------------------- truncated runs
def _cut_rows(path: Path, keep: int) -> None:
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[: 1 + keep]))


def test_truncated_csvs_make_a_run_incomplete_not_used(art, scratch):
    from introspect.experiments.analysis.summarize import summarize_sweep

    good = copy_run(art, scratch / "good")
    short_eval = copy_run(art, scratch / "short_eval")
    _cut_rows(short_eval / "eval.csv", 1)
    cut_train = copy_run(art, scratch / "cut_train")
    text = (cut_train / "train.csv").read_text()
    (cut_train / "train.csv").write_text(text[: len(text) - 7])  # mid-line
    short_train = copy_run(art, scratch / "short_train")
    _cut_rows(short_train / "train.csv", 8)
    runs = {(2, 0.0, "bbrl"): [good, short_eval, cut_train, short_train]}
    s = summarize_sweep(runs, n_resamples=100)
    assert (s.n_runs.used, s.n_runs.failed) == (1, 3)
    reasons = {Path(f.run_dir).name: f.reason for f in s.failed}
    assert "1 of the 2 evaluations" in reasons["short_eval"] and "incomplete" in reasons["short_eval"]
    assert "cut short" in reasons["cut_train"]
    assert "8 of the 12 training episodes" in reasons["short_train"]


def test_report_lists_a_truncated_run_as_incomplete(art, scratch):
    from introspect.experiments.layout import RunKey
    from introspect.experiments.presets import PRESETS
    from introspect.experiments.sweep.plan import plan

    def run_dir(*key):
        return RunKey(*key).folder

    root = scratch / "sweep"
    root.mkdir()
    smoke = PRESETS["smoke"]
    (root / "preset.json").write_text(json.dumps(asdict(smoke)))
    jobs = {j.output_dir: j for j in plan(smoke).jobs}
    for variant in ("bbrl", "bbrl_scaled"):  # two finished runs of the preset's size (12 episodes, eval every 6)
        out = copy_run(art, root / run_dir(2, 0.0, variant, 0))
        # the identity the plan gives that place: the runs are the preset's, only one is cut short
        (out / "config.json").write_text(json.dumps(jobs[run_dir(2, 0.0, variant, 0)].spec.identity()))
    _cut_rows(root / run_dir(2, 0.0, "bbrl_scaled", 0) / "eval.csv", 1)
    code, err = main("report", root, "--json")
    assert code == 0, err
    summary = json.loads((root / "summary.json").read_text())
    failed = {f["run_dir"]: f["reason"] for f in summary["failed"]}
    assert "incomplete" in failed[run_dir(2, 0.0, "bbrl_scaled", 0)]
    assert summary["n_runs"]["used"] == 1
    assert "incomplete" in (root / "report.md").read_text()


# ----------------------------------------------------------------------------- the sweep folder and its preset.json
def test_report_on_bad_folders_and_presets(scratch):
    from introspect.experiments.presets import PRESETS

    root = scratch / "sweep"
    root.mkdir()
    (root / "preset.json").write_text("[1]\n")
    refused(main("report", root), 2, "not a preset")
    bad = {**asdict(PRESETS["smoke"]), "episodes": "many"}
    (root / "preset.json").write_text(json.dumps(bad))
    refused(main("report", root), 2, "episodes")
    (root / "preset.json").write_text(json.dumps({**asdict(PRESETS["smoke"]), "eval_every": -3}))
    refused(main("report", root), 2, "eval_every")
    for field, huge in (("exp2_seeds", 10**12), ("episodes", 10**12), ("tsne_points", 10**12),
                        ("behaviour_episodes", [4, 4, 10**12])):  # refused, not a report grown without bound
        (root / "preset.json").write_text(json.dumps({**asdict(PRESETS["smoke"]), field: huge}))
        refused(main("report", root), 2, f"preset field {field}")
    (root / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"])))
    if not ROOT:
        return
    env = {"HOME": str(scratch), "MPLCONFIGDIR": str(scratch / "mpl")}
    os.chmod(root, 0o777)
    (root / "runs").mkdir()
    os.chmod(root / "runs", 0)  # an unreadable run folder: its runs are listed as failed, the report is made
    r = run_cli("report", root, "--json", preexec_fn=_as_nobody, env=env)
    assert r.returncode == 0, r.stderr
    assert all("Permission denied" in f["reason"] for f in json.loads((root / "summary.json").read_text())["failed"])
    os.chmod(root, 0)  # the sweep folder itself unreadable: one line, exit 1
    try:
        refused(run_cli("report", root, preexec_fn=_as_nobody, env=env), 1, "permission denied")
    finally:
        os.chmod(root, 0o755)
        os.chmod(root / "runs", 0o755)


def test_preset_override_mismatch_names_the_field(scratch):
    from introspect.experiments.presets import PRESETS

    (scratch / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"])))
    line = refused(main("reproduce", "--preset", "smoke", "--episodes", "18", "--out", scratch), 2, "episodes 12")
    assert "18" in line


# ----------------------------------------------------------------------------- fuzz: preset.json, a run's config.json
_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(min_value=-10**15, max_value=10**15)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=8)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(field=st.sampled_from(sorted(f.name for f in fields(__import__("introspect.experiments.presets",
                                                                      fromlist=["Preset"]).Preset))),
       value=_JSON_VALUES)
def test_fuzz_preset_json(field, value):
    """Any value of any preset.json field is refused with one line, or is a valid preset."""
    from introspect.experiments.presets import PRESETS

    root = Path(tempfile.mkdtemp(prefix="introspect-fuzz-preset-"))
    try:
        (root / "preset.json").write_text(json.dumps({**asdict(PRESETS["smoke"]), field: value}))
        t = time.time()
        code, err = main("report", root)
        assert code in (0, 2), (field, value, code, err)
        if code == 2:
            one_line(err)
        assert time.time() - t < 60, (field, value)
    finally:
        shutil.rmtree(root, ignore_errors=True)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(config=_JSON_VALUES | st.dictionaries(st.sampled_from(["variant", "seed", "episodes", "eval_every", "noise",
                                                              "lr", "behaviours", "vae", "machine"]),
                                             _JSON_VALUES, max_size=6))
def test_fuzz_run_config_json(art, config):
    """Whatever a finished run's config.json holds, report never uses it unless it is the planned run,
    and never fails with anything but one line."""
    from introspect.experiments.layout import RunKey
    from introspect.experiments.presets import PRESETS

    def run_dir(*key):
        return RunKey(*key).folder

    root = Path(tempfile.mkdtemp(prefix="introspect-fuzz-run-"))
    try:
        (root / "preset.json").write_text(json.dumps(asdict(PRESETS["smoke"])))
        out = copy_run(art, root / run_dir(2, 0.0, "bbrl", 0))
        (out / "config.json").write_text(json.dumps(config))
        code, err = main("report", root, "--json")
        assert code in (0, 2), (config, code, err)
        if code == 2:
            one_line(err)
        else:
            assert json.loads((root / "summary.json").read_text())["n_runs"]["used"] == 0
    finally:
        shutil.rmtree(root, ignore_errors=True)
