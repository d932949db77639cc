"""Aggregate metrics (analysis/aggregate.py) on arrays whose answers are known by hand: IQM, optimality gap,
P(improvement), performance profiles, IQM curves, and the Kaplan-Meier time to learn with censoring."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from introspect.experiments.analysis import aggregate as agg


def test_iqm_is_the_mean_of_the_middle_half():
    assert agg.iqm(np.arange(8)) == pytest.approx(3.5)  # 2, 3, 4, 5 are left
    assert agg.iqm([0.0, 0.0, 1.0, 1.0]) == pytest.approx(0.5)
    assert agg.iqm([0.0, 0.1, 0.2, 10.0]) == pytest.approx(0.15)  # the outlier is cut


def test_the_optimality_gap_counts_a_score_above_the_target_as_the_target():
    assert agg.optimality_gap([0.5, 1.0, 1.2]) == pytest.approx(0.5 / 3)
    assert agg.optimality_gap([1.0, 1.0]) == 0.0 and agg.optimality_gap([0.0, 0.0]) == 1.0


def test_aggregates_give_each_metric_inside_its_interval():
    rng = np.random.default_rng(1)
    scores = rng.uniform(0, 1, 20)
    a = agg.aggregates(scores)
    assert a.runs == 20
    assert a.iqm.value == pytest.approx(agg.iqm(scores)) and a.mean.value == pytest.approx(scores.mean())
    assert a.median.value == pytest.approx(np.median(scores))
    for est in (a.iqm, a.mean, a.median, a.optimality_gap):
        assert est.ci[0] <= est.value <= est.ci[1] and est.ci[0] < est.ci[1]


@pytest.mark.parametrize(("scores", "runs", "width"), [([0.7] * 5, 5, 0.0), ([0.3], 1, 0.0),
                                                      ([0.2, math.nan, None, 0.2], 2, 0.0)])
def test_constant_single_and_non_finite_samples_as_the_papers_statistics(scores, runs, width):
    a = agg.aggregates(scores)
    assert a.runs == runs and a.iqm.ci[1] - a.iqm.ci[0] == width and a.iqm.ci[0] == a.iqm.value
    empty = agg.aggregates([math.nan])
    assert empty.runs == 0 and math.isnan(empty.iqm.value) and all(math.isnan(v) for v in empty.iqm.ci)


def test_probability_of_improvement_counts_ties_half():
    p = agg.probability_of_improvement([1, 2, 3], [0, 2])  # 1>0, 1<2, 2>0, 2=2, 3>0, 3>2: 4.5 of 6 pairs
    assert p.value == pytest.approx(0.75) and p.ci[0] <= 0.75 <= p.ci[1]
    assert agg.probability_of_improvement([1, 1], [1, 1]).value == 0.5
    assert agg.probability_of_improvement([1.0], [0.0]).ci == (1.0, 1.0)
    rng = np.random.default_rng(0)
    x, y = rng.normal(1, 1, 12), rng.normal(0, 1, 9)
    u = sps.mannwhitneyu(x, y).statistic
    assert agg.probability_of_improvement(x, y).value == pytest.approx(u / (12 * 9))


def test_the_performance_profile_is_the_fraction_above_each_tau():
    band = agg.performance_profile([0.1, 0.5, 0.9, 1.0], taus=[0.0, 0.5, 0.95])
    assert band.y.tolist() == [1.0, 0.5, 0.25]  # 0.5 is not above 0.5
    assert np.all(band.low <= band.y) and np.all(band.y <= band.high)


def test_the_iqm_curve_is_the_iqm_at_each_point():
    curves = np.array([[0.0, 0.2, 0.4], [0.0, 0.4, 0.8], [0.0, 0.6, 1.0], [1.0, 1.0, 1.0]])
    band = agg.iqm_curve([100, 200, 300], curves)
    assert band.y == pytest.approx([0.0, 0.5, 0.9])
    assert np.all(band.low <= band.y + 1e-12) and np.all(band.y <= band.high + 1e-12)
    with pytest.raises(ValueError, match="runs x 2 points"):
        agg.iqm_curve([1, 2], curves)


def test_kaplan_meier_with_censoring_as_computed_by_hand():
    """Five runs: learned at 100, 200, 300; two never did, censored at 150 and 400. At risk: 5 at 100 (S 4/5),
    3 at 200 (S 4/5 * 2/3), 2 at 300 (S * 1/2): learned 0.2, 0.467, 0.733; the median is 300."""
    t = agg.time_to_learn([100, 200, None, 300, None], [2000, 2000, 150, 2000, 400])
    assert (t.runs, t.learned) == (5, 3)
    steps = dict(zip(t.x.tolist(), t.fraction.tolist()))
    assert steps[100.0] == pytest.approx(0.2) and steps[200.0] == pytest.approx(1 - 0.8 * 2 / 3)
    assert steps[300.0] == pytest.approx(1 - 0.8 * 2 / 3 * 0.5) and t.median == 300.0
    assert np.all(t.low <= t.fraction + 1e-12) and np.all(t.fraction <= t.high + 1e-12)
    lo, hi = t.median_ci
    assert lo is not None and lo <= 300.0 and (hi is None or hi >= 300.0)


def test_no_censoring_is_the_plain_fraction_and_no_run_learned_is_zero():
    t = agg.time_to_learn([500, 1000, 1500, 2000], [2000] * 4)
    assert t.fraction.tolist() == [0.0, 0.25, 0.5, 0.75, 1.0] and t.median == 1000.0
    none = agg.time_to_learn([None, None], [2000, 2000])
    assert none.learned == 0 and none.median is None and none.fraction.max() == 0.0
    with pytest.raises(ValueError, match="after its last episode"):
        agg.time_to_learn([3000], [2000])


def test_the_log_rank_test_tells_a_fast_arm_from_a_slow_one():
    fast, slow = [100, 200, 300, 400, 500, 600], [1500, 1800, None, None, None, None]
    p = agg.logrank_p(fast, [2000] * 6, slow, [2000] * 6)
    assert p is not None and p < 0.01
    same = agg.logrank_p(fast, [2000] * 6, fast, [2000] * 6)
    assert same is not None and same > 0.9
    assert agg.logrank_p([None], [2000], [None], [2000]) is None


def test_a_threshold_relative_to_the_behaviours_ceiling():
    assert agg.learning_threshold(0.8) == 0.8 and agg.learning_threshold(0.8, ceiling=0.85) == pytest.approx(0.68)
    with pytest.raises(ValueError):
        agg.learning_threshold(0.8, ceiling=0.0)


def test_every_metric_is_deterministic():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(size=10), rng.uniform(size=10)
    assert agg.aggregates(x) == agg.aggregates(x)
    assert agg.probability_of_improvement(x, y) == agg.probability_of_improvement(x, y)
    a, b = agg.performance_profile(x), agg.performance_profile(x)
    assert np.array_equal(a.low, b.low) and np.array_equal(a.high, b.high)


def test_point_estimates_equal_rliables_on_random_data():
    """rliable's metrics (one task: a runs x 1 matrix; rliable is in the test extra, not a dependency). Its
    median is the median over tasks of each task's mean, so with one task it is the mean."""
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(7)
    for _ in range(20):
        x, y = rng.uniform(0, 1.2, rng.integers(3, 30)), rng.uniform(0, 1, rng.integers(3, 30))
        assert agg.iqm(x) == pytest.approx(metrics.aggregate_iqm(x[:, None]))
        assert agg.optimality_gap(x) == pytest.approx(metrics.aggregate_optimality_gap(x[:, None]))
        assert agg.aggregates(x).mean.value == pytest.approx(metrics.aggregate_mean(x[:, None]))
        assert agg.probability_of_improvement(x, y).value == pytest.approx(
            metrics.probability_of_improvement(x[:, None], y[:, None]))


INTERVAL_TOLERANCE = 0.04  # two percentile bootstraps of 4 000 resamples each differ by their Monte Carlo error


def test_intervals_agree_with_rliables_within_the_tolerance():
    """The same 95 % percentile intervals as rliable's ``get_interval_estimates`` (its stratified bootstrap: one
    task, so a bootstrap over runs), on random scores in [0, 1]: each end within INTERVAL_TOLERANCE."""
    metrics = pytest.importorskip("rliable.metrics")
    library = pytest.importorskip("rliable.library")
    rng = np.random.default_rng(11)
    named = {"iqm": metrics.aggregate_iqm, "mean": metrics.aggregate_mean,
             "optimality_gap": lambda s: metrics.aggregate_optimality_gap(s, 1.0)}
    for _ in range(3):
        x, y = rng.uniform(0, 1, rng.integers(10, 25)), rng.uniform(0, 1, rng.integers(10, 25))
        ours = agg.aggregates(x, n_resamples=4000)
        _, theirs = library.get_interval_estimates({"x": x[:, None]},
                                                   lambda s: np.array([f(s) for f in named.values()]), reps=4000,
                                                   random_state=np.random.RandomState(0))
        for k, name in enumerate(named):
            low, high = getattr(ours, name).ci
            assert low == pytest.approx(theirs["x"][0][k], abs=INTERVAL_TOLERANCE), name
            assert high == pytest.approx(theirs["x"][1][k], abs=INTERVAL_TOLERANCE), name
        mine = agg.probability_of_improvement(x, y, n_resamples=4000)
        _, poi = library.get_interval_estimates({"xy": (x[:, None], y[:, None])}, metrics.probability_of_improvement,
                                                reps=4000, random_state=np.random.RandomState(0))
        assert mine.ci[0] == pytest.approx(poi["xy"][0][0], abs=INTERVAL_TOLERANCE)
        assert mine.ci[1] == pytest.approx(poi["xy"][1][0], abs=INTERVAL_TOLERANCE)
