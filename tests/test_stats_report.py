"""Statistics (introspect.experiments.analysis.stats) and report (introspect.experiments.analysis.report)."""

from __future__ import annotations

import csv
import dataclasses
import json
import re

import numpy as np
import pytest
from scipy import stats as sps

from introspect.experiments.analysis import claims, report, results, stats, summarize
from introspect.experiments.analysis.claims import judge
from introspect.experiments.analysis.meta import RunMeta
from introspect.experiments.analysis.report import numbers
from introspect.experiments.analysis.report.blocks import Cell, Mark, Table
from introspect.experiments.analysis.report.document import build_document
from introspect.experiments.analysis.report.render import render_html
from introspect.experiments.analysis.summary import Difference, StatBlock, SweepSummary
from introspect.introspection.health import reconstructs_worse_than_mean
from introspect.introspection.records import VaeHealth
from introspect.machine import NOT_A_CHECKOUT, Software


def _write_report(out, summary, figures, meta=None):
    """The report of ``summary`` as the sweep writes it: judged once, then laid out."""
    return report.write_report(out, summary, judge(summary), figures, meta)


def _build_report(out, summary, meta=None):
    return report.build_report(out, summary, judge(summary), meta)

VARIANTS = ("bbrl", "bbrl_scaled", "means_fe", "means", "means_logvar", "sample")
EXP3 = ("bbrl", "means_fe", "means", "means_logvar")
# first eval episode where each variant's mean curve is >= 0.8 (None: never)
E80 = {"bbrl": None, "bbrl_scaled": 140, "means_fe": 100, "means": 120, "means_logvar": 80, "sample": 160}
EVAL_EPISODES = list(range(0, 201, 20))  # 11 points
OFFSETS = (-0.05, 0.0, 0.05)


def _curve(variant: str, offset: float) -> list[float]:
    e80 = E80[variant]
    out = []
    for e in EVAL_EPISODES:
        if e80 is None:
            base = 0.7 * e / 200
        elif e >= e80:
            base = 0.85
        elif e == e80 - 20:
            base = 0.5
        else:
            base = 0.2 * e / 200
        out.append(min(1.0, max(0.0, base + (offset if e > 0 else 0.0))))
    return out


def _write_run(path, variant: str, seed: int, offset: float, vidx: int) -> None:
    path.mkdir(parents=True)
    with open(path / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "success"])
        for e, s in zip(EVAL_EPISODES, _curve(variant, offset)):
            w.writerow([e, f"{s:.4f}"])
    rng = np.random.default_rng(100 * vidx + seed)
    with open(path / "train.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "reward", "success", "value_approach", "value_grasp", "value_retract", "behaviours"])
        for ep in range(1, 201):
            reached = 1 + (rng.random() < 0.7) + (rng.random() < 0.5)
            vals = [1.0 + 0.2 * vidx + 0.1 * rng.standard_normal(), 0.5 + 0.1 * vidx, 0.2 + 0.05 * vidx]
            cells = [f"{v:.4f}" if k < reached else "" for k, v in enumerate(vals)]
            succ = int(reached == 3 and rng.random() < 0.8)
            w.writerow([ep, f"{rng.normal(succ * 5, 1):.3f}", succ, *cells, "-".join(map(str, range(reached)))])


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    keys: dict = {}
    for vidx, v in enumerate(VARIANTS):
        dirs = []
        for seed, off in enumerate(OFFSETS):
            d = root / "exp2" / v / f"seed{seed}"
            _write_run(d, v, seed, off, vidx)
            dirs.append(d)
        keys[(2, 0.0, v)] = dirs
    failed = root / "exp2" / "bbrl" / "seed9"
    failed.mkdir(parents=True)
    (failed / "FAILED").write_text("RuntimeError: boom\ntraceback...\n")
    keys[(2, 0.0, "bbrl")] = keys[(2, 0.0, "bbrl")] + [failed]
    for noise in (0.05, 0.1):
        for vidx, v in enumerate(EXP3):
            dirs = []
            for seed, off in enumerate(OFFSETS[:2]):
                d = root / f"exp3_{noise}" / v / f"seed{seed}"
                _write_run(d, v, seed, off, vidx)
                dirs.append(d)
            keys[(3, noise, v)] = dirs
    empty = root / "exp3_0.1" / "means" / "seed7"
    empty.mkdir(parents=True)  # no eval.csv -> failed
    keys[(3, 0.1, "means")] = keys[(3, 0.1, "means")] + [empty]
    summary = summarize.summarize_sweep(keys, n_resamples=2000)
    return root, keys, summary


# --------------------------------------------------------------------------- primitives


def test_episodes_to_reach():
    eps = np.array([0, 100, 200, 300])
    assert stats.episodes_to_reach(eps, [0.1, 0.5, 0.8, 0.9]) == 200
    assert stats.episodes_to_reach(eps, [0.1, 0.85, 0.7, 0.9]) == 100
    assert stats.episodes_to_reach(eps, [0.1, 0.5, 0.79, 0.7]) is None
    assert stats.episodes_to_reach(eps, [0.1, 0.5, 0.6, 0.7], threshold=0.6) == 200
    # 0.8 computed as a mean over seeds may be 0.7999999...: still counts
    m = np.mean([[0.7, 0.8, 0.9]], axis=1)[0] * np.ones(4)
    assert stats.episodes_to_reach(eps, m) == 0
    assert stats.episodes_to_reach(eps, [np.nan, 0.9, 0.9, 0.9]) == 100


def test_welch_matches_scipy():
    a = [0.71, 0.74, 0.69, 0.77, 0.72]
    b = [0.62, 0.70, 0.58, 0.66, 0.64]
    ref = sps.ttest_ind(a, b, equal_var=False)
    w = stats.welch(a, b)
    assert w["p"] == pytest.approx(ref.pvalue, rel=1e-12)
    assert w["t"] == pytest.approx(ref.statistic, rel=1e-12)
    w1 = stats.welch([0.5], b)
    assert np.isnan(w1["p"]) and np.isnan(w1["t"]) and w1["n_a"] == 1
    assert np.isnan(stats.welch([0.5, np.nan], [0.1, 0.2])["p"])


def test_bootstrap_ci():
    rng = np.random.default_rng(1)
    small = rng.normal(0.5, 0.1, 10)
    big = rng.normal(0.5, 0.1, 400)
    lo, hi = stats.bootstrap_ci(small, n_resamples=2000)
    assert lo <= small.mean() <= hi
    lo2, hi2 = stats.bootstrap_ci(big, n_resamples=2000)
    assert lo2 <= big.mean() <= hi2
    assert hi2 - lo2 < hi - lo
    assert stats.bootstrap_ci(small, n_resamples=2000) == (lo, hi)  # deterministic
    assert stats.bootstrap_ci([0.3]) == (0.3, 0.3)
    assert stats.bootstrap_ci([0.4, 0.4, 0.4]) == pytest.approx((0.4, 0.4))
    assert all(np.isnan(stats.bootstrap_ci([])))
    assert stats.bootstrap_ci([0.2, None, np.nan]) == (0.2, 0.2)
    lo, hi = stats.bootstrap_diff_ci(big + 0.1, big, n_resamples=2000)
    assert lo <= 0.1 <= hi


def test_moving_average_ignores_nan():
    x = np.array([1.0, np.nan, 3.0, np.nan, np.nan, np.nan])
    m = stats.moving_average(x, window=2)
    assert m[0] == 1.0 and m[1] == 1.0 and m[2] == 3.0 and m[3] == 3.0 and np.isnan(m[4])


def test_load_run(sweep):
    root, keys, _ = sweep
    run = results.load_run(keys[(2, 0.0, "means")][0])
    assert run.eval_episodes.tolist() == EVAL_EPISODES
    assert run.eval_success.shape == (11,)
    assert run.train_values.shape == (200, 3)
    assert np.isnan(run.train_values[:, 2]).any() and not np.isnan(run.train_values[:, 0]).any()
    assert run.train_reward.shape == (200,) and len(run.train_behaviours) == 200
    with pytest.raises(results.RunLoadError):
        results.load_run(root / "nowhere")


# --------------------------------------------------------------------------- sweep summary


def test_summarize_sweep(sweep):
    _, keys, typed = sweep
    summary = typed.to_json()  # the summary.json document
    assert SweepSummary.from_json(summary) == typed
    text = json.dumps(summary, allow_nan=False)  # JSON-serialisable, no NaN
    assert json.loads(text) == summary
    exp2 = summary["experiment2"]
    assert list(exp2["variants"]) == list(VARIANTS)
    for v in VARIANTS:
        g = exp2["variants"][v]
        assert g["n_seeds"] == 3
        assert g["episodes_to_threshold"] == E80[v]
        assert len(g["success_mean"]) == 11 and len(g["success_ci_low"]) == 11
        assert g["final_success"]["mean"] == pytest.approx(_curve(v, 0.0)[-1], abs=1e-6)
        assert set(g["state_values"]) == {"approach", "grasp", "retract"}
        assert len(g["value_curves"]["approach"]) == 200
        seeds = g["episodes_to_threshold_seeds"]
        assert seeds["n_reached"] == (0 if E80[v] is None else 3)
    # Welch on per-seed mean success equals scipy's
    a = [np.mean(_curve("means_logvar", o)) for o in OFFSETS]
    b = [np.mean(_curve("bbrl", o)) for o in OFFSETS]
    ref = sps.ttest_ind(a, b, equal_var=False).pvalue
    assert exp2["welch_vs_bbrl"]["means_logvar"]["p"] == pytest.approx(ref, rel=1e-3)
    assert set(exp2["welch_vs_bbrl"]) == set(VARIANTS) - {"bbrl"}
    d = exp2["differences_vs_bbrl"]["means_logvar"]
    assert d["mean_success_gain"]["diff"] == pytest.approx(np.mean(a) - np.mean(b), abs=1e-3)
    # V(approach) = 1.0 + 0.2 * (index of the variant) + noise
    assert d["state_value_diff"]["approach"]["diff"] == pytest.approx(0.2 * VARIANTS.index("means_logvar"), abs=0.05)
    assert d["episodes_to_threshold_diff"] is None  # bbrl never reached
    # experiment 3 per noise level
    exp3 = summary["experiment3"]
    assert exp3["noise_levels"] == [0.05, 0.1]
    assert [blk["noise"] for blk in exp3["by_noise"]] == [0.05, 0.1]
    for blk in exp3["by_noise"]:
        assert list(blk["variants"]) == list(EXP3)
        assert blk["variants"]["means_fe"]["episodes_to_threshold"] == 100
    # failed runs listed and excluded
    failed = {f["run_dir"]: f for f in summary["failed"]}
    assert len(failed) == 2 and summary["n_runs"] == {"used": 18 + 16, "failed": 2}
    fr = [f for f in summary["failed"] if f["variant"] == "bbrl"][0]
    assert fr["reason"] == "RuntimeError: boom" and fr["experiment"] == 2
    assert exp2["variants"]["bbrl"]["n_seeds"] == 3
    assert any(f["reason"] == "missing eval.csv" for f in summary["failed"])


def test_evaluate_claims(sweep):
    _, _, summary = sweep
    rows = claims.evaluate_claims(summary)
    assert [r.key for r in rows] == [c.key for c in claims.CLAIMS]
    assert len(rows) >= 11 + 18
    json.dumps([r.to_json() for r in rows], allow_nan=False)
    by = {r.key: r for r in rows}
    assert all(r.agree in (True, False, None) for r in rows)
    assert by["bbrl_episodes_to_80"].agree is None  # never reached, only 200 episodes
    assert by["means_fe_episodes_to_80"].ours == 100 and by["means_fe_episodes_to_80"].agree is False
    # clearly better than bbrl here, but no bbrl seed ever reached 80 %: no baseline to judge against
    assert by["welch_means_logvar"].ours < 0.05 and by["welch_means_logvar"].agree is None
    assert "never learned" in by["welch_means_logvar"].note
    assert by["means_logvar_best"].ours == "means_logvar" and by["means_logvar_best"].agree is True
    # the same verdicts from the summary.json document read back
    assert claims.evaluate_claims(SweepSummary.from_json(summary.to_json())) == rows
    # no experiment at all: every claim "cannot tell"
    assert all(r.agree is None for r in claims.evaluate_claims(summarize.summarize_sweep({})))


# --------------------------------------------------------------------------- report


def _tiny_png(path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    FigureCanvasAgg(fig)
    fig.add_subplot(1, 1, 1).scatter([0, 1], [1, 0])
    fig.savefig(path, format="png")


def test_report(sweep, tmp_path):
    _, _, summary = sweep
    tsne = tmp_path / "tsne_in.png"
    _tiny_png(tsne)
    out = tmp_path / "out"
    figures = report.make_figures(summary, out / "figures", {"fig4_tsne": tsne, "video": tmp_path / "none.gif"})
    names = [p.name for p in figures]
    assert names == ["fig3_bbrl_success.png", "fig4_tsne.png", "fig5_variants_success.png", "fig6_state_values.png",
                     "fig7_noise.png", "final_success_bars.png", "train_reward.png",
                     "agg_performance_profile.png", "agg_iqm_curve.png", "agg_time_to_learn.png"]
    assert all(p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in figures)
    meta = RunMeta(preset="test", wall_time=3723.4, command="introspect reproduce --preset test",
                   machine="2 cores", date="2024-01-01")
    html_path, md_path = _write_report(out, summary, figures, meta)
    html_text, md = html_path.read_text(), md_path.read_text()
    assert 'src="http' not in html_text and 'href="http' not in html_text and "http://" not in html_text
    assert not re.search(r"<(script|link)\b", html_text)
    assert html_text.count("data:image/png;base64,") >= 4
    assert "How close are we to the paper" in html_text and "cannot tell" in html_text
    assert "figures/fig3_bbrl_success.png" in md and "figures/fig4_tsne.png" in md
    assert "Paper Fig. 6" in md and "1h 02m 03s" in md
    assert "FAILED" in md and "RuntimeError: boom" in html_text
    assert "Experiment 3" in md and "10 %" in md
    # deterministic: the same summary, or its summary.json read back, gives the same report
    html_path2, md_path2 = _write_report(out, SweepSummary.from_json(json.loads(json.dumps(summary.to_json()))),
                                               figures, meta)
    assert md_path2.read_text() == md and html_path2.read_text() == html_text
    assert not list(out.glob(".*tmp"))


def test_report_without_experiment3_or_data(sweep, tmp_path):
    _, _, summary = sweep
    s = dataclasses.replace(summary, experiment3=None)
    figs = report.make_figures(s, tmp_path / "a" / "figures")
    assert "fig7_noise.png" not in [p.name for p in figs] and len(figs) >= 4
    _write_report(tmp_path / "a", s, figs, RunMeta())
    empty = summarize.summarize_sweep({})
    assert report.make_figures(empty, tmp_path / "b" / "figures") == []
    h, m = _build_report(tmp_path / "b", empty, RunMeta(preset="smoke"))
    assert "Not run in this sweep" in m.read_text()
    assert report.write_summary(tmp_path / "b", empty).is_file()


# --------------------------------------------------------------------------- seed outcomes, VAE health, cost


def _run(success, behaviours):
    n = len(behaviours)
    return results.RunCurves("r", np.array([0, 100, 200]), np.array(success, dtype=float),
                           train_episodes=np.arange(1, n + 1), train_reward=np.zeros(n), train_success=np.zeros(n),
                           train_values=np.zeros((n, 3)), train_behaviours=list(behaviours))


def test_locked_seeds():
    tail = lambda seq, k, other="0-1-2": [other] * (100 - k) + [seq] * k  # noqa: E731 - last 100 of 1000
    mixed = ["0-1-2", "0-2-1", "1-0-2"] * 300
    runs = [
        _run([0.0, 0.5, 0.9], ["0-2-1"] * 1000),  # reached 80 %: never locked
        _run([0.0, 0.1, 0.1], mixed + tail("0-2-1", 95)),  # 95 % one wrong order in the last 100: locked
        _run([0.0, 0.1, 0.1], mixed + tail("0-2-1", 90)),  # exactly 90 %: locked
        _run([0.0, 0.1, 0.1], mixed + tail("0-2-1", 89)),  # 89 %: not locked
        _run([0.0, 0.1, 0.1], ["0-2-1"] * 900 + ["0-1-2"] * 100),  # fixed order dominates the tail: not locked
        _run([0.0, 0.1, 0.1], [""] * 1000),  # no behaviours logged (old run): not locked
    ]
    assert [stats.is_locked(r.train_behaviours, False) for r in runs[1:]] == [True, True, False, False, False]
    g, _ = summarize.summarize_group(runs, n_resamples=200)
    o = g.seed_outcomes
    assert (o.n, o.reached, o.locked, o.undecided) == (6, 1, 2, 0)
    assert [s.locked for s in o.per_seed] == [False, True, True, False, False, False]
    assert o.per_seed[1].tail_sequence == "0-2-1" and o.per_seed[1].tail_episodes == 100
    assert "0-1-2" in o.rule and "90 %" in o.rule
    # the tail is max(50, 10 %): 200 episodes -> the last 50
    assert stats.dominant_sequence(["0-1-2"] * 150 + ["2-1-0"] * 50) == ("2-1-0", 1.0, 50)
    assert stats.is_locked(["2-1-0"] * 49, False) is None  # under 50 episodes: cannot tell
    assert g.success_per_seed[1] == [0.0, 0.1, 0.1] and len(g.success_per_seed) == 6


def test_summary_has_seed_curves_and_control(sweep):
    _, _, summary = sweep
    exp2 = summary.experiment2
    g = exp2.variants["means"]
    assert len(g.success_per_seed) == 3 and all(len(row) == 11 for row in g.success_per_seed)
    assert g.seed_outcomes.reached == 3 and g.seed_outcomes.locked == 0
    assert set(exp2.welch_vs_bbrl_scaled) == set(VARIANTS) - {"bbrl", "bbrl_scaled"}
    assert exp2.differences_vs_bbrl_scaled["means"].mean_success_gain.diff is not None
    assert summary.experiment3.at(0.05).welch_vs_bbrl_scaled == {}  # no control there
    assert len(g.value_curves.at("grasp")) == len(g.value_curves.episodes) == len(g.train_curves.reward) == 200


def _health(active, collapsed=None):
    return {"active_units": active, "latent": 50, "kl_per_dim": [0.5 / (i + 1) if i < active else 1e-4
                                                                 for i in range(50)],
            "recon_r2": 0.4, "collapsed": active < 5 if collapsed is None else collapsed, "threshold": 0.01,
            "rows": 3000, "standardize": True}


def test_report_vae_health_cost_and_collapse_warning(sweep, tmp_path):
    _, _, summary = sweep
    doc = summary.to_json()
    doc["vae"] = [{"noise": n, "health": _health(a)} for n, a in ((0.0, 18), (0.05, 16), (0.1, 20))]
    doc["sweep_cost"] = {"workers": 2, "wall_seconds": 1234.0, "busy_core_seconds": 2300.0, "efficiency": 0.93,
                         "physics_seconds": 900.0, "physics_ratio": 0.39,
                         "by_kind": {"choreographer": {"count": 80, "core_seconds": 2000.0, "share": 0.87,
                                                       "env_steps": 150000},
                                     "train-vae": {"count": 3, "core_seconds": 300.0, "share": 0.13, "env_steps": 0}}}
    doc["machine"] = {"cpu": "Test CPU 9000", "torch_cpu_capability": "AVX2", "torch": "2.x"}
    s = SweepSummary.from_json(doc)
    figs = report.make_figures(s, tmp_path / "ok" / "figures")
    assert "vae_kl_per_dim.png" in [p.name for p in figs]
    _, md_path = _write_report(tmp_path / "ok", s, figs, RunMeta())
    md = md_path.read_text()
    assert "WARNING" not in md and "†" not in md
    assert "## Experiment 1" in md and "18 of 50" in md and "figures/vae_kl_per_dim.png" in md
    assert md.index("figures/vae_kl_per_dim.png") < md.index("## Experiment 2")  # shown in experiment 1
    assert "## Where the time went" in md and "Test CPU 9000" in md and "| choreographer | 80 |" in md
    assert "Locked seeds:" in md and " locked seeds |" in md and " seeds reaching 80 % |" in md

    # the noise-0 VAE collapsed: a warning at the top, every variant but bbrl marked with a footnote
    doc["vae"][0]["health"] = _health(2)
    html_path, md_path = _write_report(tmp_path / "bad", SweepSummary.from_json(doc), figs, RunMeta())
    md = md_path.read_text()
    assert "WARNING" in md and md.index("WARNING") < md.index("## Run")
    assert "noise 0 %" in md[:md.index("## Run")]
    exp2 = md[md.index("## Experiment 2"):md.index("## Experiment 3")]
    assert "2C: means + log-var †" in exp2 and "control: BBRL, scaled fc2 †" in exp2
    assert "BBRL (baseline) †" not in md and "Reads a collapsed VAE" in exp2
    exp3 = md[md.index("## Experiment 3"):md.index("## Where the time went")]
    assert "†" not in exp3  # the noise levels' own VAEs are healthy
    claims_sec = md[md.index("## How close"):md.index("## Experiment 1")]
    assert "†" in claims_sec and "| YES |" in md
    assert 'class="warning"' in html_path.read_text()


def test_the_document_lays_out_the_judgement_it_is_given(sweep):
    """The report computes no verdict: a hand-made judgement's one claim row is what its claims table shows."""
    from introspect.experiments.analysis.judgement import ClaimRow, Judgement

    _, _, summary = sweep
    row = ClaimRow(key="made_up", claim="a claim made for this test", paper="yes", ours=0.5, ours_text="half",
                   agree=True, note="", rule="a rule made for this test", unit="", experiment=2, noise=0.0,
                   vae_collapsed=False)
    made = dataclasses.replace(judge(summary), claims=[row])  # the summary's own VAE marks, one made-up claim
    assert isinstance(made, Judgement)
    doc = build_document(summary, made, [], RunMeta())
    tables = [b for sec in doc.sections if sec.title == "How close are we to the paper" for b in sec.blocks
              if isinstance(b, Table)]
    assert len(tables[0].rows) == 1 and "a claim made for this test" in str(tables[0].rows[0])


def test_the_html_styles_verdicts_and_failed_rows_from_their_cells_not_their_text(sweep):
    """A verdict cell and a failed run's first cell carry their mark as data; a cell that merely reads
    "agree" or starts with "FAILED: " (a note, a run folder's name) is not styled."""
    _, _, summary = sweep
    doc = build_document(summary, judge(summary), [], RunMeta())
    cells = [c for s in doc.sections for b in s.blocks if isinstance(b, Table) for row in b.rows for c in row]
    marks = [c.mark for c in cells if isinstance(c, Cell)]
    assert marks.count(Mark.FAILED) == len(summary.failed) == 2
    assert sum(m in (Mark.AGREE, Mark.DISAGREE, Mark.CANNOT_TELL) for m in marks) == len(claims.CLAIMS)
    page = render_html(type(doc)("t", [type(doc.sections[0])("s", [Table(["a", "b"], [
        ["agree", Cell.verdict(True)], ["FAILED: not a run", Cell.failed("2")]])])]))
    assert "<td>agree</td>" in page and '<td class="agree">agree</td>' in page
    assert "<td>FAILED: not a run</td>" in page and '<td class="failed">FAILED: 2</td>' in page


def test_the_documents_cells_hold_typed_numbers_that_write_themselves():
    """A table cell holds the number and its kind; how it reads is the kind's (numbers.py), one place."""
    stat = StatBlock(mean=0.5, std=0.1, ci=(0.25, 0.75), n=3, per_seed=[0.4, 0.5, 0.6])
    assert str(numbers.PercentCI(stat)) == "50.0 % [25.0, 75.0]" and str(numbers.PercentCI(None)) == "—"
    assert str(numbers.PointsCI(Difference(-0.031, (-0.05, 0.01)))) == "-3.1 pp [-5.0, +1.0]"
    assert str(numbers.ValueCI(Difference(0.5, (None, None)))) == "+0.50"
    assert [str(numbers.PValue(p)) for p in (0.01234, 3e-6, None)] == ["0.0123", "3.0e-06", "—"]
    assert [str(numbers.WallTime(x)) for x in (3725.4, 65, None)] == ["1h 02m 05s", "1m 05s", "—"]
    assert [str(numbers.Plain(x)) for x in (True, 7, 0.123456, None)] == ["True", "7", "0.1235", "—"]
    assert str(numbers.Plain(0.5, ".3f")) == "0.500" and f"{numbers.Percent(0.256)}" == "25.6 %"


def test_a_vae_that_reconstructs_worse_than_the_mean_is_flagged(sweep, tmp_path):
    """R² below 0 with 18 active units: not collapsed, but flagged by the health check and in the report."""
    assert reconstructs_worse_than_mean(VaeHealth(recon_r2=-1.846))
    assert not any(reconstructs_worse_than_mean(VaeHealth(recon_r2=r)) for r in (0.0, 0.4, None, float("nan")))
    _, _, summary = sweep
    doc = summary.to_json()
    doc["vae"] = [{"noise": n, "health": {**_health(18), "recon_r2": r}} for n, r in ((0.0, -1.846), (0.05, 0.4))]
    s = SweepSummary.from_json(doc)
    assert s.vae_worse_than_mean(0.0) and not s.vae_worse_than_mean(0.05) and not s.vae_collapsed(0.0)
    md = _write_report(tmp_path / "r", s, [], RunMeta())[1].read_text()
    top = md[:md.index("## Run")]
    assert "reconstructs its data worse than predicting each dimension's mean" in top and "-1.846" in top
    assert "noise 0 %" in top and "5 %" not in top
    assert "| -1.846 (worse than the mean) |" in md and "| 0.400 |" in md
    assert "†" not in md  # the variants read the encoder, which is not collapsed: no number is marked
    healthy = {**doc, "vae": [{"noise": 0.0, "health": _health(18)}]}
    assert "worse than" not in _write_report(tmp_path / "h", SweepSummary.from_json(healthy), [],
                                                   RunMeta())[1].read_text()


def _at_scale(summary: SweepSummary, episodes: int, seeds: int, success: float) -> SweepSummary:
    """The summary with every group's scale and success replaced: what a sweep that small would hold."""
    doc = summary.to_json()
    for blk in [doc["experiment2"], *doc["experiment3"]["by_noise"]]:
        for g in blk["variants"].values():
            g.update(n_seeds=seeds, last_eval_episode=episodes, episodes_to_threshold=None)
            g["episodes_to_threshold_seeds"]["n_reached"] = 0
            g["seed_outcomes"].update(n=seeds, locked=0, undecided=seeds if episodes < 50 else 0, reached=0)
            for key in ("final_success", "mean_success"):
                g[key].update(mean=success, ci=[success, success])
            g["success_mean"] = [success] * len(g["success_mean"])
        blk["welch_vs_bbrl"] = {}
    return SweepSummary.from_json(doc)


def test_a_report_below_the_scale_of_the_claims_opens_with_a_wiring_check_banner(sweep, tmp_path):
    _, _, summary = sweep
    smoke = _at_scale(summary, episodes=12, seeds=1, success=0.0)
    md = _write_report(tmp_path / "s", smoke, [], RunMeta(preset="smoke"))[1].read_text()
    first = md[:md.index("## Run")]
    assert first.index("## ⚠ A wiring check, not a result") < first.index("WARNING")
    assert "preset smoke" in first and "its numbers mean nothing" in first and "1 seed(s) of 12" in first
    assert "The quick preset is the smallest that tells them." in first
    # longer runs that still tell no claim (no baseline that learns) are below the scale too
    flat = _at_scale(summary, episodes=200, seeds=3, success=0.0)
    assert "wiring check" in _write_report(tmp_path / "f", flat, [], RunMeta())[1].read_text()
    # the synthetic sweep itself tells some claims: no banner
    assert "wiring check" not in _write_report(tmp_path / "o", summary, [], RunMeta())[1].read_text()


def test_the_summary_and_the_run_section_record_the_version_and_the_commit(sweep, tmp_path):
    _, _, summary = sweep
    made = dataclasses.replace(summary, software=Software(version="9.9.9", commit="ab" * 20))
    doc = json.loads(json.dumps(made.to_json()))
    assert doc["software"] == {"version": "9.9.9", "commit": "ab" * 20}
    assert SweepSummary.from_json(doc) == made
    md = _write_report(tmp_path / "r", made, [], RunMeta())[1].read_text()
    run = md[md.index("## Run"):md.index("## How close")]
    assert "| introspect version | 9.9.9 |" in run and f"| git commit | {'ab' * 20} |" in run
    installed = dataclasses.replace(summary, software=Software(version="9.9.9", commit=NOT_A_CHECKOUT))
    assert "| git commit | not a git checkout |" in _write_report(tmp_path / "i", installed, [],
                                                                       RunMeta())[1].read_text()
    # a summary made before the field: it reads, writes back without it, and its report has no such rows
    old = summary.to_json()
    assert "software" not in old and SweepSummary.from_json(old).software is None
    assert "introspect version" not in _write_report(tmp_path / "o", summary, [], RunMeta())[1].read_text()
