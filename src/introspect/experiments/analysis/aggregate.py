"""Aggregate metrics as deep RL reports them now, on arrays only (numbers in, numbers out), beside the paper's
own statistics in :mod:`.stats`.

* Agarwal et al., *Deep Reinforcement Learning at the Edge of the Statistical Precipice* (NeurIPS 2021),
  with the definitions of its library ``rliable``: the interquartile mean (IQM, the 25 % trimmed mean), the
  optimality gap, the probability of improvement P(X > Y), performance profiles and IQM sample-efficiency
  curves, each with a percentile bootstrap interval over runs. One task here, so rliable's stratified
  bootstrap is a plain bootstrap over runs. They are written over scipy (``trim_mean``, ``bootstrap``), a few
  lines each, rather than depending on ``rliable``, which pulls in pandas, arch, statsmodels and seaborn.
  The point estimates equal rliable 1.2.0's on random data, and the intervals are within 0.04 of its own
  (``tests/test_aggregate.py``; rliable is in the test extra). ``median`` here is the median over runs;
  rliable's is the median over tasks of each task's mean, which with one task is the mean.
* Time to learn, a time-to-event question: a run has learned at its first evaluation at or above a threshold,
  and a run that never gets there is censored at its last evaluation. The Kaplan-Meier estimate of the
  fraction learned by episode x (``scipy.stats.ecdf`` on censored data, Greenwood's interval; the exact
  Clopper-Pearson interval where no run is censored before the last one learned, when the estimate is a plain
  proportion), the median time to learn, and the log-rank test between two arms (``scipy.stats.logrank``).

The conventions of :mod:`.stats` hold: non-finite samples are dropped, one sample or constant samples give
an interval of zero width, no sample gives NaN, and every bootstrap has a fixed seed (deterministic).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats as sps

from introspect.experiments.analysis.stats import EPS, _finite, bootstrap_ci

TRIM = 0.25  # the IQM: the mean of the middle 50 % of the runs' scores
GAMMA = 1.0  # the optimality gap's target: success is already in [0, 1]
RESAMPLES = 10_000
Interval = tuple[float, float]


# ----------------------------------------------------------------------------- point estimates over runs
def iqm(scores: ArrayLike, axis: int | None = None) -> float | np.ndarray:
    """The interquartile mean: the mean of the scores left after cutting 25 % at each end."""
    return sps.trim_mean(np.asarray(scores, dtype=float), TRIM, axis=axis)


def optimality_gap(scores: ArrayLike, gamma: float = GAMMA, axis: int | None = None) -> float | np.ndarray:
    """How far the scores fall short of ``gamma`` on average (a score above it counts as ``gamma``)."""
    return np.mean(gamma - np.minimum(np.asarray(scores, dtype=float), gamma), axis=axis)


def _median(scores: ArrayLike, axis: int | None = None) -> float | np.ndarray:
    return np.median(np.asarray(scores, dtype=float), axis=axis)


def _mean(scores: ArrayLike, axis: int | None = None) -> float | np.ndarray:
    return np.mean(np.asarray(scores, dtype=float), axis=axis)


@dataclass(frozen=True)
class Estimate:
    """A point estimate over runs and its percentile bootstrap interval."""

    value: float
    ci: Interval


@dataclass(frozen=True)
class Aggregates:
    """rliable's four aggregate metrics of one arm's scores (one per run)."""

    runs: int
    iqm: Estimate
    mean: Estimate
    median: Estimate
    optimality_gap: Estimate


def _estimate(x: np.ndarray, stat: Callable[..., float | np.ndarray], seed: int, n_resamples: int) -> Estimate:
    if x.size == 0:
        return Estimate(math.nan, (math.nan, math.nan))
    return Estimate(float(stat(x)), bootstrap_ci(x, stat, n_resamples=n_resamples, seed=seed))


def aggregates(scores: ArrayLike, seed: int = 0, n_resamples: int = RESAMPLES) -> Aggregates:
    """IQM, mean, median and optimality gap of one arm's scores (e.g. each run's final success), each with
    its 95 % bootstrap interval over runs."""
    x = _finite(scores)
    return Aggregates(runs=int(x.size), iqm=_estimate(x, iqm, seed, n_resamples),
                      mean=_estimate(x, _mean, seed, n_resamples), median=_estimate(x, _median, seed, n_resamples),
                      optimality_gap=_estimate(x, optimality_gap, seed, n_resamples))


# ----------------------------------------------------------------------------- comparing two arms
def _p_greater(x: np.ndarray, y: np.ndarray, axis: int = -1) -> float | np.ndarray:
    """P(X > Y) + P(X = Y) / 2 over every pair (the Mann-Whitney U over n_x n_y), along ``axis``."""
    x, y = np.moveaxis(x, axis, -1), np.moveaxis(y, axis, -1)
    greater = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    ties = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return greater + 0.5 * ties


def probability_of_improvement(x: ArrayLike, y: ArrayLike, seed: int = 0, n_resamples: int = RESAMPLES) -> Estimate:
    """P(X > Y): the chance that a run of arm X scores above a run of arm Y (ties count half), with the
    percentile bootstrap interval resampling each arm's runs on its own."""
    a, b = _finite(x), _finite(y)
    if a.size == 0 or b.size == 0:
        return Estimate(math.nan, (math.nan, math.nan))
    value = float(_p_greater(a, b))
    if (np.all(a == a[0]) and np.all(b == b[0])) or a.size * b.size == 1:
        return Estimate(value, (value, value))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sps.bootstrap((a, b), _p_greater, n_resamples=n_resamples, method="percentile", paired=False,
                            vectorized=True, rng=np.random.default_rng(seed))
    return Estimate(value, (float(res.confidence_interval.low), float(res.confidence_interval.high)))


# ----------------------------------------------------------------------------- profiles and curves
@dataclass(frozen=True)
class Band:
    """A curve over ``x`` and its pointwise 95 % bootstrap band."""

    x: np.ndarray
    y: np.ndarray
    low: np.ndarray
    high: np.ndarray


def _resampled(mat: np.ndarray, stat: Callable[[np.ndarray, int], np.ndarray], seed: int,
               n_resamples: int) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise percentile band of ``stat(runs, axis)`` (rows: runs) over resampled rows, all resamples
    at once (``stat`` reduces the runs' axis it is given)."""
    rng = np.random.default_rng(seed)
    n = mat.shape[0]
    if n < 2:
        point = stat(mat, 0)
        return point, point
    idx = rng.integers(0, n, size=(n_resamples, n))
    values = stat(mat[idx], 1)
    return np.percentile(values, 2.5, axis=0), np.percentile(values, 97.5, axis=0)


def performance_profile(scores: ArrayLike, taus: ArrayLike | None = None, seed: int = 0,
                        n_resamples: int = RESAMPLES) -> Band:
    """The fraction of runs whose score exceeds τ, for each τ (default: 101 points of [0, 1]), with its band."""
    x = _finite(scores)
    t = np.linspace(0.0, 1.0, 101) if taus is None else np.asarray(taus, dtype=float)
    if x.size == 0:
        nan = np.full(len(t), math.nan)
        return Band(t, nan, nan, nan)

    def above(runs: np.ndarray, axis: int) -> np.ndarray:
        return (runs[..., None] > t).mean(axis=axis)

    low, high = _resampled(x, above, seed, n_resamples)
    return Band(t, above(x, 0), low, high)


def iqm_curve(points: ArrayLike, curves: ArrayLike, seed: int = 0, n_resamples: int = RESAMPLES) -> Band:
    """The sample-efficiency curve: the IQM over runs at each evaluation point (``curves``: one row per run,
    one column per point of ``points``), with its pointwise band."""
    mat = np.asarray(curves, dtype=float)
    if mat.ndim != 2 or mat.shape[1] != len(np.asarray(points)):
        raise ValueError(f"curves must be runs x {len(np.asarray(points))} points, got shape {mat.shape}")
    mat = mat[np.all(np.isfinite(mat), axis=1)]
    x = np.asarray(points)
    if mat.shape[0] == 0:
        nan = np.full(len(x), math.nan)
        return Band(x, nan, nan, nan)

    def stat(runs: np.ndarray, axis: int) -> np.ndarray:
        return np.asarray(iqm(runs, axis=axis))

    low, high = _resampled(mat, stat, seed, n_resamples)
    return Band(x, stat(mat, 0), low, high)


# ----------------------------------------------------------------------------- time to learn
def learning_threshold(threshold: float, ceiling: float | None = None) -> float:
    """The success at which a run counts as learned: ``threshold`` itself, or (``ceiling`` given: the
    behaviours' fixed-order success) that share of the ceiling, so that runs on behaviours of different
    ceilings compare fairly."""
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"threshold must be in (0, 1], got {threshold}")
    if ceiling is None:
        return threshold
    if not 0.0 < ceiling <= 1.0:
        raise ValueError(f"ceiling must be in (0, 1], got {ceiling}")
    return threshold * ceiling


@dataclass(frozen=True)
class TimeToLearn:
    """The Kaplan-Meier estimate of the fraction of runs learned by episode ``x`` (its steps), its 95 % band
    (exact where no run is censored before the last one learned, Greenwood's otherwise), and the median time
    to learn (None: the fraction never reaches one half) with its interval (a None bound: not reached within
    the training)."""

    runs: int
    learned: int  # runs that learned within their training (the others are censored)
    x: np.ndarray
    fraction: np.ndarray
    low: np.ndarray
    high: np.ndarray
    median: float | None
    median_ci: tuple[float | None, float | None]


def _censored(first: Sequence[int | None], last: Sequence[int]) -> sps.CensoredData:
    if len(first) != len(last) or not first:
        raise ValueError(f"need one last episode per run, got {len(first)} runs and {len(last)} last episodes")
    for f, end in zip(first, last):
        if f is not None and f > end:
            raise ValueError(f"a run learned at episode {f}, after its last episode {end}")
    events = [float(f) for f in first if f is not None]
    censored = [float(end) for f, end in zip(first, last) if f is None]
    return sps.CensoredData(uncensored=events, right=censored)


def _crossing(x: np.ndarray, y: np.ndarray) -> float | None:
    hit = np.flatnonzero(y >= 0.5 - EPS)
    return float(x[hit[0]]) if hit.size else None


def time_to_learn(first: Sequence[int | None], last: Sequence[int]) -> TimeToLearn:
    """Time to learn of one arm: ``first[i]``, run i's first evaluation episode at the threshold (None: it
    never got there, censored at ``last[i]``, its last evaluation episode)."""
    data = _censored(first, last)
    learned = sum(f is not None for f in first)
    if learned == 0:  # no event: the fraction learned is 0 up to the end of the longest run
        x = np.array([0.0, float(max(last))])
        zero = np.zeros(2)
        return TimeToLearn(len(first), 0, x, zero, zero, zero, None, (None, None))
    res = sps.ecdf(data)
    x = np.concatenate([[0.0], res.cdf.quantiles])
    fraction = np.concatenate([[0.0], res.cdf.probabilities])
    ends = [end for f, end in zip(first, last) if f is None]
    if not ends or min(ends) >= max(f for f in first if f is not None):
        # no run is censored before the last run learned (one training length, the sweeps' case): at every x
        # the estimate is the plain fraction k/n, and the exact Clopper-Pearson interval holds (Greenwood's
        # has no variance at 0 or 1, which a few seeds reach)
        n = len(first)
        bounds = [sps.binomtest(int(round(p * n)), n).proportion_ci(0.95, method="exact") for p in fraction[1:]]
        low = np.concatenate([[0.0], [b.low for b in bounds]])
        high = np.concatenate([[0.0], [b.high for b in bounds]])
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a band at 0 or 1 has no Greenwood variance: nothing is bounded
            band = res.cdf.confidence_interval(confidence_level=0.95)
        low = np.concatenate([[0.0], np.nan_to_num(band.low.probabilities, nan=0.0)])
        high = np.concatenate([[0.0], np.nan_to_num(band.high.probabilities, nan=1.0)])
    median = _crossing(x, fraction)
    return TimeToLearn(len(first), learned, x, fraction, np.clip(low, 0.0, 1.0), np.clip(high, 0.0, 1.0), median,
                       (_crossing(x, high), _crossing(x, low)))


def logrank_p(first_a: Sequence[int | None], last_a: Sequence[int], first_b: Sequence[int | None],
              last_b: Sequence[int]) -> float | None:
    """The log-rank test's two-sided p of two arms' times to learn (None: no run of either arm learned)."""
    a, b = _censored(first_a, last_a), _censored(first_b, last_b)
    if not any(f is not None for f in (*first_a, *first_b)):
        return None
    return float(sps.logrank(a, b).pvalue)
