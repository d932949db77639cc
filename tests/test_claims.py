"""The paper's claims as data (introspect.experiments.analysis.claims): rules evaluated on synthetic summaries
(written as summary.json documents, read with SweepSummary.from_json) and on the committed one."""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path

import pytest

from introspect.experiments.analysis import claims
from introspect.experiments.analysis.gather import _vae_health_records
from introspect.experiments.analysis.report.warnings import warning_sections
from introspect.experiments.analysis.summary import SweepSummary

EPISODES = list(range(0, 2001, 200))  # 11 evaluation points
# a quick-preset sweep's summary as the schema-1 code wrote it (MuJoCo 3.11.0, commit 25434fc): the verdicts
# and values below are pinned on it
COMMITTED_SUMMARY = Path(__file__).parent / "data" / "quick-summary-schema1.json.gz"


def _stat(mean):
    return {"mean": mean, "std": 0.0, "ci": [mean, mean], "n": 1, "per_seed": [mean]}


def _diff(d=None):
    return {"diff": d, "ci": [None, None] if d is None else [d - 0.05, d + 0.05]}


def _group(e80=None, curve=None, final=0.5, mean=0.4, n=5, reached=None, last=2000):
    curve = curve if curve is not None else [0.5] * len(EPISODES)
    reached = (n if e80 is not None else 0) if reached is None else reached
    return {"n_seeds": n, "run_dirs": [], "eval_episodes": EPISODES, "success_mean": curve,
            "success_std": [0.0] * len(curve), "success_ci_low": curve, "success_ci_high": curve,
            "success_per_seed": [], "threshold": 0.8, "episodes_to_threshold": e80,
            "episodes_to_threshold_seeds": {"per_seed": [], "n_reached": reached, "mean": None, "ci": [None, None],
                                            "note": ""},
            "seed_outcomes": {"n": n, "reached": reached, "locked": 0, "undecided": 0, "rule": "", "per_seed": []},
            "final_success": _stat(final), "mean_success": _stat(mean), "state_values": {},
            "value_curves": {"window": 50, "episodes": [], "approach": [], "grasp": [], "retract": []},
            "train_curves": {"window": 50, "episodes": [], "reward": [], "success": []},
            "n_train_episodes": 0, "last_eval_episode": last}


def _comparison(mean_gain=None, final_gain=None):
    return {"mean_success_gain": _diff(mean_gain), "final_success_gain": _diff(final_gain)}


def _block(noise, variants, final_gain=None):
    return {"noise": noise, "variants": variants, "welch_vs_bbrl": {}, "welch_vs_bbrl_scaled": {},
            "differences_vs_bbrl": {v: _comparison(final_gain=d) for v, d in (final_gain or {}).items()},
            "differences_vs_bbrl_scaled": {}, "best_variant_by_mean_success": None}


def _summary(exp2=None, exp3=None, vae=None) -> SweepSummary:
    """A summary.json document (schema 2) read back: ``exp3`` experiment 3's blocks, ``vae`` {noise: health}."""
    s = {"schema_version": 2, "threshold": 0.8, "baseline": "bbrl", "variant_order": [], "variant_labels": {},
         "decision_points": ["approach", "grasp", "retract"], "value_window": 50, "experiment2": exp2,
         "experiment3": None, "failed": [], "n_runs": {"used": 0, "failed": 0}}
    if exp3 is not None:
        exp3 = sorted(exp3, key=lambda blk: blk["noise"])
        s["experiment3"] = {"noise_levels": [blk["noise"] for blk in exp3], "by_noise": exp3}
    if vae is not None:
        s["vae"] = [{"noise": noise, "health": h} for noise, h in sorted(vae.items())]
    return SweepSummary.from_json(s)


def _rows(summary):
    rows = claims.evaluate_claims(summary)
    json.dumps([r.to_json() for r in rows], allow_nan=False)
    return {r.key: r for r in rows}


def test_table_is_complete_and_readable():
    keys = [c.key for c in claims.CLAIMS]
    assert len(keys) == len(set(keys)) == 12 + 2 * 3 * 3
    for c in claims.CLAIMS:
        assert c.text and c.rule.text.startswith("agree if") and c.unit
    assert "90 %" in claims.higher_at_share().text


def test_exp2_episodes_claim_agree_disagree_undecided():
    def row(e80, last=2000):
        return _rows(_summary(exp2=_block(0.0, {"means_fe": _group(e80, last=last)})))["means_fe_episodes_to_80"]

    assert row(700).agree is True and row(700).ours == 700
    assert row(100).agree is False and "faster than the paper" in row(100).note
    assert row(None).agree is False  # never within 2000 episodes
    assert row(None, last=200).agree is None  # too short to tell
    r = _rows(_summary())["means_fe_episodes_to_80"]
    assert r.agree is None and "not run" in r.note
    # BBRL never reaching 80 %: cannot tell before 2 500 evaluated episodes, disagree after; never "agree"
    def bbrl(e80, last):
        return _rows(_summary(exp2=_block(0.0, {"bbrl": _group(e80, last=last)})))["bbrl_episodes_to_80"].agree

    assert bbrl(None, 1500) is None and bbrl(None, 2000) is None
    assert bbrl(None, 2500) is False and bbrl(None, 5000) is False
    assert bbrl(1800, 2000) is True and bbrl(900, 2000) is False


def _outcomes(group, locked, n=10):
    group["n_seeds"] = n
    group["seed_outcomes"].update({"n": n, "reached": n - locked, "locked": locked})
    return group


def test_bbrl_learns_needs_few_locked_seeds_and_final_success():
    def row(locked, final, n=10):
        exp2 = _block(0.0, {"bbrl": _outcomes(_group(final=final), locked, n)})
        return _rows(_summary(exp2=exp2))["bbrl_learns"]

    assert row(2, 0.6).agree is True and row(0, 0.95).agree is True
    assert row(3, 0.9).agree is False  # too many locked
    assert row(1, 0.55).agree is False  # too little final success
    assert row(1, 0.8, n=5).agree is True and row(2, 0.8, n=5).agree is False  # 2 of 10 -> 1 of 5
    assert _rows(_summary())["bbrl_learns"].agree is None


def test_a_mostly_locked_bbrl_gets_no_agree_on_any_bbrl_row():
    """6 of 10 BBRL seeds locked: every row about BBRL, or against it, is disagree or cannot tell."""
    curve = [0.0] * 5 + [0.95] * 6
    good = {"n_seeds": 10, "curve": curve}
    variants = {"bbrl": _outcomes(_group(None, curve=[0.3] * 11, final=0.4, mean=0.25), 6)}
    for v in ("means_fe", "means", "means_logvar", "sample"):
        variants[v] = _outcomes(_group(600, curve=good["curve"], final=0.95, mean=0.8), 0)
    exp2 = _block(0.0, variants, final_gain={v: 0.55 for v in variants if v != "bbrl"})
    for v in variants:
        if v != "bbrl":
            exp2["differences_vs_bbrl"][v].update({
                "mean_success_gain": {"diff": 0.55, "ci": [0.5, 0.6]},
                "state_value_diff": {p: {"diff": x, "ci": [x - 0.1, x + 0.1]}
                                     for p, x in (("approach", 1.0), ("grasp", 0.5), ("retract", 0.25))}})
    exp2["welch_vs_bbrl"] = {v: {"p": 0.001, "t": 5.0, "n_a": 10, "n_b": 10, "mean_a": 0.8, "mean_b": 0.25}
                             for v in variants if v != "bbrl"}
    exp3 = []
    for noise in claims.EXP3_NOISE:
        vs = {"bbrl": _outcomes(_group(None, curve=[0.2] * 11, final=0.2), 6)}
        vs.update({v: _outcomes(_group(600, curve=curve, final=0.95), 0) for v in claims.EXP3_VARIANTS})
        exp3.append(_block(noise, vs, final_gain={v: 0.7 for v in claims.EXP3_VARIANTS}))
    rows = _rows(_summary(exp2=exp2, exp3=exp3))
    about_bbrl = [c.key for c in claims.CLAIMS if "bbrl" in c.variants]
    assert {c.key for c in claims.CLAIMS if c.vs_bbrl} <= set(about_bbrl)
    assert len(about_bbrl) >= 10
    agreed = [k for k in about_bbrl if rows[k].agree is True]
    assert agreed == []
    assert rows["bbrl_learns"].agree is False
    assert "locked in 6 of 10" in rows["welch_means_fe"].note
    # the same summary with a learning BBRL (1 of 10 locked, 4 reached 80 %) does agree on the comparisons
    exp2["variants"]["bbrl"]["seed_outcomes"]["locked"] = 1
    exp2["variants"]["bbrl"]["episodes_to_threshold_seeds"]["n_reached"] = 4
    assert _rows(_summary(exp2=exp2, exp3=exp3))["welch_means_fe"].agree is True
    # experiment 3's BBRL not locked but never at 80 % in any seed: still no baseline
    for blk in exp3:
        blk["variants"]["bbrl"]["seed_outcomes"]["locked"] = 0
    rows = _rows(_summary(exp2=exp2, exp3=exp3))
    assert {k: (rows[k].agree, rows[k].note) for k in rows if k.startswith("exp3_")
            and not (rows[k].agree is None and "never learned" in rows[k].note)} == {}


def test_best_variant_and_gain_ignore_the_control():
    variants = {"bbrl": _group(mean=0.40, reached=4), "bbrl_scaled": _group(mean=0.90),
                "means_logvar": _group(mean=0.44)}
    exp2 = _block(0.0, variants)
    exp2["differences_vs_bbrl"] = {"bbrl_scaled": _comparison(mean_gain=0.5),
                                   "means_logvar": {"mean_success_gain": {"diff": 0.04, "ci": [0.01, 0.07]},
                                                    "final_success_gain": {"diff": 0.02, "ci": [None, None]}}}
    rows = _rows(_summary(exp2=exp2))
    assert rows["means_logvar_best"].ours == "means_logvar" and rows["means_logvar_best"].agree is True
    assert rows["introspection_success_gain"].ours == pytest.approx(4.0)
    assert rows["introspection_success_gain"].agree is True  # |4.0 - 3.6| <= 3


def _exp3(noise, groups, final_gain=None):
    return [_block(noise, groups, final_gain)]


def test_exp3_converges_faster():
    def verdict(e_v, e_b):
        # some bbrl seeds reach 80 % on their own curves (it learns), whether or not its mean curve does
        s = _summary(exp3=_exp3(0.05, {"bbrl": _group(e_b, reached=2), "means": _group(e_v)}))
        return _rows(s)["exp3_0.05_means_faster"]

    assert verdict(400, 1200).agree is True
    assert verdict(400, 1200).ours == "400 vs 1200"
    assert verdict(400, None).agree is True  # bbrl's mean curve never reaches 80 %
    no_seed = _summary(exp3=_exp3(0.05, {"bbrl": _group(None, reached=0), "means": _group(400)}))
    assert _rows(no_seed)["exp3_0.05_means_faster"].agree is None  # no bbrl seed ever did: no baseline
    assert verdict(1200, 400).agree is False
    assert verdict(400, 400).agree is False  # not faster
    assert verdict(None, 400).agree is False  # only bbrl reaches it: disagreement
    assert verdict(None, None).agree is None  # neither: cannot tell
    assert _rows(_summary())["exp3_0.05_means_faster"].agree is None  # not run
    # the 10 % row reads its own level
    s = _summary(exp3=_exp3(0.1, {"bbrl": _group(1000), "means": _group(200)}))
    assert _rows(s)["exp3_0.1_means_faster"].agree is True and _rows(s)["exp3_0.05_means_faster"].agree is None


def test_exp3_higher_throughout_rule():
    base = [0.3] * 11

    def verdict(curve):
        s = _summary(exp3=_exp3(0.1, {"bbrl": _group(curve=base, reached=1), "means_fe": _group(curve=curve)}))
        return _rows(s)["exp3_0.1_means_fe_higher_throughout"]

    above_10 = [0.2] + [0.6] * 10  # >= bbrl at 10/11 = 90.9 % of the points
    above_9 = [0.2, 0.2] + [0.6] * 9  # 9/11 = 81.8 %
    assert verdict(above_10).agree is True and verdict(above_10).ours == pytest.approx(90.9)
    assert verdict(above_9).agree is False
    assert verdict(base).agree is False  # equal everywhere is not "higher"
    assert "90 %" in verdict(base).rule


def test_exp3_final_and_the_2c_exception():
    groups = {"bbrl": _group(reached=3), "means_fe": _group(), "means_logvar": _group()}
    rows = _rows(_summary(exp3=_exp3(0.05, groups, {"means_fe": 0.10, "means_logvar": 0.10})))
    assert rows["exp3_0.05_means_fe_final"].agree is True and rows["exp3_0.05_means_fe_final"].ours == 10
    assert rows["exp3_0.05_means_logvar_final"].paper == "not higher"
    assert rows["exp3_0.05_means_logvar_final"].agree is False  # 2C ended higher: disagrees with the paper
    rows = _rows(_summary(exp3=_exp3(0.05, groups, {"means_fe": -0.02, "means_logvar": -0.02})))
    assert rows["exp3_0.05_means_fe_final"].agree is False
    assert rows["exp3_0.05_means_logvar_final"].agree is True


def test_collapsed_vae_marks_dependent_claims():
    exp2 = _block(0.0, {"bbrl": _group(None), "means_fe": _group(700)})
    vae = {0.0: {"active_units": 2, "latent": 50, "collapsed": False}}  # < 5 active units counts as collapsed
    rows = _rows(_summary(exp2=exp2, vae=vae))
    assert rows["means_fe_episodes_to_80"].vae_collapsed is True
    assert rows["bbrl_episodes_to_80"].vae_collapsed is False  # bbrl reads no VAE
    assert rows["exp3_0.05_means_fe_faster"].vae_collapsed is False  # another level's VAE
    healthy = _rows(_summary(exp2=exp2, vae={0.0: {"active_units": 18, "latent": 50, "collapsed": False}}))
    assert not any(r.vae_collapsed for r in healthy.values())


def test_control_gains():
    exp2 = _block(0.0, {"bbrl": _group(), "bbrl_scaled": _group(), "means": _group()})
    exp2["differences_vs_bbrl"] = {"means": _comparison(mean_gain=0.20)}
    exp2["differences_vs_bbrl_scaled"] = {"means": {"mean_success_gain": {"diff": 0.05, "ci": [-0.02, 0.12]},
                                                    "final_success_gain": _diff()}}
    exp2["welch_vs_bbrl_scaled"] = {"means": {"p": 0.3, "t": 1.1, "n_a": 5, "n_b": 5, "mean_a": 0.5, "mean_b": 0.45}}
    (row,) = claims.control_gains(_summary(exp2=exp2))
    assert row.variant == "means"
    assert row.gain_vs_bbrl_pp == pytest.approx(20) and row.gain_vs_control_pp == pytest.approx(5)
    assert row.remaining == pytest.approx(0.25) and row.welch_p_vs_control == 0.3
    assert row.gain_vs_control_ci_pp == pytest.approx((-2, 12))
    del exp2["variants"]["bbrl_scaled"]
    assert claims.control_gains(_summary(exp2=exp2)) == []


# the verdicts on that summary, pinned: a change to a rule, or to how the summary is read, shows here
COMMITTED_VERDICTS = {  # its report: 21 agree, 9 disagree, none untold
    "bbrl_learns": True, "bbrl_episodes_to_80": False, "means_fe_episodes_to_80": True,
    "means_episodes_to_80": False, "means_logvar_episodes_to_80": True, "means_logvar_best": True,
    "introspection_success_gain": False, "means_logvar_value_gain_approach": False,
    "means_logvar_value_gain_grasp": False, "means_logvar_value_gain_retract": False, "welch_means_fe": True,
    "welch_means_logvar": True,
    "exp3_0.05_means_fe_faster": True, "exp3_0.05_means_fe_higher_throughout": True,
    "exp3_0.05_means_fe_final": False, "exp3_0.05_means_faster": True, "exp3_0.05_means_higher_throughout": True,
    "exp3_0.05_means_final": False, "exp3_0.05_means_logvar_faster": True,
    "exp3_0.05_means_logvar_higher_throughout": True, "exp3_0.05_means_logvar_final": True,
    "exp3_0.1_means_fe_faster": True, "exp3_0.1_means_fe_higher_throughout": True,
    "exp3_0.1_means_fe_final": True, "exp3_0.1_means_faster": True, "exp3_0.1_means_higher_throughout": True,
    "exp3_0.1_means_final": True, "exp3_0.1_means_logvar_faster": True,
    "exp3_0.1_means_logvar_higher_throughout": True, "exp3_0.1_means_logvar_final": False,
}


def test_the_committed_summary_keeps_its_verdicts():
    summary = SweepSummary.from_json(json.loads(gzip.decompress(COMMITTED_SUMMARY.read_bytes())))
    rows = claims.evaluate_claims(summary)
    assert [r.key for r in rows] == list(COMMITTED_VERDICTS)
    assert {r.key: r.agree for r in rows} == COMMITTED_VERDICTS
    assert claims.evaluate_claims(SweepSummary.from_json(summary.to_json())) == rows  # schema 1 read, 2 written
    assert all(isinstance(r, claims.ClaimRow) for r in rows)
    assert [g.variant for g in claims.control_gains(summary)] == ["means_fe", "means", "means_logvar", "sample"]


def test_a_row_that_cannot_be_told_says_what_it_needs_and_which_preset_tells_it():
    Need = claims.Need

    def bbrl_row(last, n=3):
        return _rows(_summary(exp2=_block(0.0, {"bbrl": _group(None, n=n, last=last)})))["bbrl_episodes_to_80"]

    short = bbrl_row(1500)
    assert (short.agree, short.need) == (None, Need.EPISODES)
    assert short.told_by is None and "reproduce --episodes 2500" in short.note  # no preset runs 2 500 episodes
    two = _rows(_summary(exp2=_block(0.0, {"means_fe": _group(None, n=3, last=200)})))["means_fe_episodes_to_80"]
    assert (two.need, two.told_by) == (Need.EPISODES, "quick")  # quick: 2 000 episodes, 3 seeds
    # a larger sweep than quick is never told to run quick: only a preset at no smaller a scale
    ten = _rows(_summary(exp2=_block(0.0, {"means_fe": _group(None, n=10, last=200)})))["means_fe_episodes_to_80"]
    assert ten.told_by == "paper"
    # Welch's test with one seed each: more seeds
    exp2 = _block(0.0, {"bbrl": _group(mean=0.2, n=1, reached=1), "means_fe": _group(mean=0.8, n=1)})
    exp2["welch_vs_bbrl"] = {"means_fe": {"p": None, "t": None, "n_a": 1, "n_b": 1, "mean_a": 0.8, "mean_b": 0.2}}
    welch = _rows(_summary(exp2=exp2))["welch_means_fe"]
    assert (welch.agree, welch.need, welch.told_by) == (None, Need.SEEDS, "quick")
    # a baseline that never learned: a preset with more of it
    no_seed = _summary(exp3=_exp3(0.05, {"bbrl": _group(None, n=3, reached=0, last=2000), "means": _group(400, n=3)}))
    row = _rows(no_seed)["exp3_0.05_means_faster"]
    assert (row.agree, row.need, row.told_by) == (None, Need.BASELINE, "paper")
    assert row.note.startswith("cannot tell at this scale: needs a baseline that learns")
    # nothing run: the runs; and the row reads back from its JSON as itself
    empty = _rows(_summary())["exp3_0.1_means_faster"]
    assert (empty.need, empty.told_by) == (Need.RUN, "quick")  # smoke runs experiment 3 at 5 % only
    assert claims.ClaimRow.from_json(json.loads(json.dumps(row.to_json()))) == row
    # a row that is told needs nothing
    told = bbrl_row(2500)
    assert (told.agree, told.need, told.told_by) == (False, None, None)


def test_a_reading_that_fails_for_another_reason_than_missing_data_is_not_hidden(monkeypatch):
    """Only Undecided (what the summary lacks) becomes "cannot tell"; any other error is a bug and surfaces."""
    def broken(summary):
        raise KeyError("a bug in a reading")

    row = claims.CLAIMS[0]
    monkeypatch.setattr(claims, "CLAIMS", (claims.Claim(**{**vars(row), "ours": broken}), *claims.CLAIMS[1:]))
    with pytest.raises(KeyError, match="a bug in a reading"):
        claims.evaluate_claims(_summary())


def test_a_welch_test_without_its_statistic_cannot_be_told():
    bbrl, v = _group(), _group()
    exp2 = _block(0.0, {"bbrl": bbrl, "means_fe": v})
    exp2["welch_vs_bbrl"] = {"means_fe": {"t": None, "p": 0.01, "n_a": 5, "n_b": 5, "mean_a": 0.5, "mean_b": 0.4}}
    r = _rows(_summary(exp2))["welch_means_fe"]
    assert r.agree is None and "needs" in r.note and r.need == claims.Need.SEEDS


def _smoke_scale_group():
    """One seed trained 12 episodes that never succeeded: the lock rule cannot tell it (under 50 episodes)."""
    g = _group(None, curve=[0.0, 0.0, 0.0], final=0.0, mean=0.0, n=1, reached=0, last=12)
    g["eval_episodes"] = [0, 6, 12]
    g["seed_outcomes"]["undecided"] = 1
    return g


def test_a_summary_at_the_smoke_scale_tells_no_claim():
    """1 seed, 12 episodes, every variant at 0 %: no verdict is supported, every row is cannot tell."""
    from introspect.choreographer import VARIANTS

    exp2 = _block(0.0, {v: _smoke_scale_group() for v in VARIANTS},
                  final_gain={v: 0.0 for v in VARIANTS if v != "bbrl"})
    exp3 = _block(0.05, {v: _smoke_scale_group() for v in ("bbrl", *claims.EXP3_VARIANTS)},
                  final_gain={v: 0.0 for v in claims.EXP3_VARIANTS})
    rows = _rows(_summary(exp2=exp2, exp3=[exp3]))
    assert {k: r.agree for k, r in rows.items() if r.agree is not None} == {}
    learns = rows["bbrl_learns"]
    assert (learns.need, learns.told_by) == (claims.Need.EPISODES, "quick")
    assert "after only 12 evaluated episodes" in learns.note
    best = rows["means_logvar_best"]
    assert best.ours is None and best.need == claims.Need.EPISODES and "no variant learned" in best.note


def test_bbrl_learns_cannot_tell_before_its_scale_but_can_disagree_after():
    def row(final, last, locked=0, undecided=0, n=10):
        g = _outcomes(_group(final=final, last=last), locked, n)
        g["seed_outcomes"]["undecided"] = undecided
        return _rows(_summary(exp2=_block(0.0, {"bbrl": g})))["bbrl_learns"]

    assert row(0.3, 1000).agree is None and row(0.3, 1000).need == claims.Need.EPISODES
    assert row(0.3, 2000).agree is False  # trained as long as the paper's BBRL: a real disagreement
    assert row(0.9, 12).agree is True  # learning early is learning
    assert row(0.9, 2000, locked=3).agree is False  # 3 locked of 10 is too many, however short
    # seeds the lock rule could not tell may be locked: 1 locked + 2 untold could make 3 of 10
    tipping = row(0.9, 2000, locked=1, undecided=2)
    assert tipping.agree is None and "too short for the lock rule" in tipping.note
    assert row(0.9, 2000, locked=1, undecided=1).agree is True  # 2 of 10 at worst: still agree
    assert "cannot tell if" in claims.learns().text and "2000" in claims.learns().text


def test_the_best_variant_is_named_only_when_there_is_one():
    def row(means, reached=1):
        variants = {v: _group(mean=m, reached=reached) for v, m in means.items()}
        return _rows(_summary(exp2=_block(0.0, variants)))["means_logvar_best"]

    tie = row({"bbrl": 0.5, "means": 0.7, "means_logvar": 0.7})
    assert (tie.agree, tie.ours, tie.need) == (None, None, claims.Need.SEEDS)
    assert tie.ours_text == "tie: means = means_logvar" and "a tie" in tie.note
    nobody = row({"bbrl": 0.1, "means_logvar": 0.05}, reached=0)
    assert nobody.agree is None and "no variant learned" in nobody.note
    assert row({"bbrl": 0.5, "means_logvar": 0.7}).agree is True
    assert row({"bbrl": 0.7, "means_logvar": 0.5}).agree is False
    assert "tie" not in str(row({"bbrl": 0.7, "means_logvar": 0.5}).ours_text)


def test_an_episodes_range_is_not_disagreed_with_before_its_upper_end():
    """2A at ~700 (400-1000): a curve evaluated to 600 that has not reached 80 % may still reach it by 1000."""
    def row(last):
        return _rows(_summary(exp2=_block(0.0, {"means_fe": _group(None, last=last)})))["means_fe_episodes_to_80"]

    assert row(600).agree is None and row(600).need == claims.Need.EPISODES
    assert row(1000).agree is False
    assert "< 1000 evaluated episodes" in row(600).rule


def test_a_vae_whose_health_cannot_be_read_is_shown_and_marks_what_reads_it(tmp_path):
    """An unreadable vae.json, or one with numbers no VAE has (-5 active units, an R² of inf), is kept with
    its problem: the health table and a warning show it, and the claims that read that VAE say so."""
    good = {"active_units": 18, "latent": 50, "collapsed": False, "recon_r2": 0.4}
    for name, text in (("ok", json.dumps({"health": good})), ("garbled", "{not json"),
                       ("negative", json.dumps({"health": {**good, "active_units": -5}})),
                       ("too_many", json.dumps({"health": {**good, "active_units": 51}})),
                       ("r2", json.dumps({"health": {**good, "recon_r2": float("inf")}}))):
        (tmp_path / f"{name}.json").write_text(text)
    got = _vae_health_records(tmp_path, {0.0: "garbled.pt", 0.05: "ok.pt", 0.1: "negative.pt", 0.2: "too_many.pt",
                                         0.3: "r2.pt"})
    assert [(h.noise, h.health is None) for h in got] == [(0.0, True), (0.05, False), (0.1, True), (0.2, True),
                                                            (0.3, True)]
    assert "garbled.json" in got[0].problem and "active units -5" in got[2].problem
    assert "active units 51" in got[3].problem and "R² inf" in got[4].problem
    exp2 = _block(0.0, {"bbrl": _group(None), "means_fe": _group(700)})
    summary = dataclasses.replace(_summary(exp2=exp2), vae=got)
    assert SweepSummary.from_json(summary.to_json()) == summary
    rows = _rows(summary)
    assert "health here is unreadable" in rows["means_fe_episodes_to_80"].note
    assert "unreadable" not in rows["bbrl_episodes_to_80"].note  # bbrl reads no VAE
    judged = claims.judge(summary)
    assert [n for n, _ in judged.unreadable_health] == [0.0, 0.1, 0.2, 0.3]
    assert any("health record is unreadable" in s.title for s in warning_sections(summary, judged, None))
