"""The aggregate metrics in the summary, the claims and the report (on the committed schema-1 quick summary,
whose per-seed numbers make them)."""

from __future__ import annotations

import gzip
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from introspect.experiments.analysis.claims import judge
from introspect.experiments.analysis.meta import RunMeta
from introspect.experiments.analysis.report import build_report
from introspect.experiments.analysis.summarize import with_aggregates
from introspect.experiments.analysis.summary import SweepSummary

SCHEMA1 = Path(__file__).parent / "data" / "quick-summary-schema1.json.gz"


@pytest.fixture(scope="module")
def summaries() -> tuple[SweepSummary, SweepSummary]:
    old = SweepSummary.from_json(json.loads(gzip.decompress(SCHEMA1.read_bytes())))
    return old, with_aggregates(old, n_resamples=500)


def test_an_older_summary_gets_its_aggregates_from_its_own_per_seed_numbers(summaries):
    old, new = summaries
    assert old.experiment2.variants["bbrl"].aggregates is None and old.experiment2.improvement_vs_bbrl is None
    g = old.experiment2.variants["bbrl"]
    a = new.experiment2.variants["bbrl"].aggregates
    final = [x for x in g.final_success.per_seed if x is not None]
    assert a.runs == len(final) == g.n_seeds
    assert a.mean_final.value == pytest.approx(np.mean(final), abs=1e-6)
    ttl = a.time_to_learn  # the seeds' own first evaluations at 80 %, those the summary records
    reached = [e for e in g.episodes_to_threshold_seeds.per_seed if e is not None]
    assert ttl.learned == len(reached) and ttl.runs == g.n_seeds
    assert len(reached) == g.n_seeds == 3 and ttl.median == sorted(reached)[1]  # all learned: the middle one
    assert set(new.experiment2.improvement_vs_bbrl) == {v for v in new.experiment2.variants if v != "bbrl"}
    assert "bbrl" not in (new.experiment2.improvement_vs_bbrl_scaled or {})
    assert "bbrl_scaled" not in (new.experiment2.improvement_vs_bbrl_scaled or {})
    assert all(b.variants[v].aggregates is not None for b in new.experiment3.by_noise for v in b.variants)
    # already made: kept as it is; and the document reads back as itself
    assert with_aggregates(new, n_resamples=500) == new
    assert SweepSummary.from_json(json.loads(json.dumps(new.to_json()))) == new


def test_the_claims_verdicts_do_not_move_and_welch_rows_show_p_improvement(summaries):
    old, new = summaries
    before, after = judge(old).claims, judge(new).claims
    assert [(r.key, r.agree, r.ours) for r in before] == [(r.key, r.agree, r.ours) for r in after]
    welch = [r for r in after if r.key.startswith("welch_")]
    assert welch and all("> bbrl) = " in r.note for r in welch)
    assert not any("> bbrl) = " in r.note for r in before)


def test_the_report_has_the_aggregate_sections_and_figures(summaries, tmp_path):
    old, new = summaries
    build_report(tmp_path, new, judge(new), RunMeta(), {})
    md = (tmp_path / "report.md").read_text()
    for name in ("agg_performance_profile", "agg_iqm_curve", "agg_time_to_learn"):
        assert (tmp_path / "figures" / f"{name}.png").stat().st_size > 1000
        assert f"figures/{name}.png" in md.split("## Experiment 2: aggregate metrics")[1].split("\n## ")[0]
    assert "## Experiment 3: aggregate metrics" in md and "median time to learn" in md
    assert "Agarwal et al." in md.split("## Methods")[1]
    plain = tmp_path / "plain"
    build_report(plain, replace(old, experiment3=None), judge(old), RunMeta(), {})  # no aggregates: no section
    assert "aggregate metrics" not in (plain / "report.md").read_text()
    assert not (plain / "figures" / "agg_iqm_curve.png").exists()
