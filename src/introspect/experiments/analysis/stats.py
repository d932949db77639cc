"""Statistics on arrays only (bootstrap, Welch, curves, the lock rule), as rliable's ``metrics.py``:
numbers in, numbers out; nothing here knows a run folder or a summary.

Conventions used throughout (also stated in the report):

* "over seeds" statistics treat every seed (run) as one sample; ``std`` is the
  sample standard deviation (``ddof=1``; 0 for a single seed);
* 95 % confidence intervals are percentile bootstrap intervals
  (``scipy.stats.bootstrap``, 10 000 resamples, fixed seed, so the summary is
  deterministic); with a single sample or constant samples the interval
  collapses to ``(value, value)``; with no finite sample it is ``(NaN, NaN)``;
* episodes-to-80 % is read off the *mean* success curve over seeds (first
  evaluation episode where it is ≥ the threshold);
* a seed is *locked* (:func:`is_locked`) when its own evaluation curve never
  reaches the threshold and, over its last 10 % of training episodes (at least
  50), one behaviour sequence other than the fixed order ``0-1-2`` makes up
  ≥ 90 % of the episodes: it settled on a wrong order and stopped exploring.
"""

from __future__ import annotations

import math
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats as sps

from introspect.env import BEHAVIOURS

VALUE_WINDOW = 50  # episodes of the trailing moving average of the training curves
EPS = 1e-9  # tolerance for "mean curve >= threshold" (0.8 stored as 0.7999999...)
FIXED_ORDER = "-".join(str(i) for i in range(len(BEHAVIOURS)))  # "0-1-2": approach, grasp, retract
LOCK_TAIL_FRACTION, LOCK_TAIL_MIN, LOCK_SHARE = 0.10, 50, 0.90
LOCK_RULE = (f"a seed is locked when its evaluation success never reaches the threshold and, in its last "
             f"{100 * LOCK_TAIL_FRACTION:g} % of training episodes (at least {LOCK_TAIL_MIN}), one behaviour "
             f"sequence other than the fixed order {FIXED_ORDER} makes up ≥ {100 * LOCK_SHARE:g} % of episodes")


def episodes_to_reach(episodes: ArrayLike, mean_curve: ArrayLike, threshold: float = 0.8) -> int | None:
    """First evaluation episode at which ``mean_curve >= threshold`` (within 1e-9); None if never."""
    ep = np.asarray(episodes)
    curve = np.asarray(mean_curve, dtype=float)
    if ep.shape != curve.shape:
        raise ValueError("episodes and mean_curve must have the same length")
    hit = np.flatnonzero(np.isfinite(curve) & (curve >= threshold - EPS))
    return int(ep[hit[0]]) if hit.size else None


def dominant_sequence(behaviours: Sequence[str]) -> tuple[str | None, float, int]:
    """The most frequent behaviour sequence over a run's last training episodes:
    ``(sequence, share, episodes)``, over the last max(50, 10 %) episodes (all if fewer).
    Empty cells (old runs, no decision logged) count in the denominator but never win."""
    n = len(behaviours)
    k = min(n, max(LOCK_TAIL_MIN, math.ceil(LOCK_TAIL_FRACTION * n)))
    if k == 0:
        return None, math.nan, 0
    counts = Counter(b for b in behaviours[n - k:] if b)
    if not counts:
        return None, 0.0, k
    seq, c = max(counts.items(), key=lambda kv: (kv[1], kv[0] == FIXED_ORDER, kv[0]))
    return seq, c / k, k


def is_locked(behaviours: Sequence[str], reached: bool) -> bool | None:
    """:data:`LOCK_RULE`. None when the run has fewer than 50 training episodes (cannot tell)."""
    if reached:
        return False
    if len(behaviours) < LOCK_TAIL_MIN:
        return None
    seq, share, _ = dominant_sequence(behaviours)
    return bool(seq is not None and seq != FIXED_ORDER and share >= LOCK_SHARE - EPS)


def _finite(samples: Any) -> np.ndarray:
    x = np.asarray([math.nan if v is None else v for v in np.ravel(np.asarray(samples, dtype=object))], dtype=float)
    return x[np.isfinite(x)]


def bootstrap_ci(
    samples: Any,
    stat: Callable[..., Any] = np.mean,  # scipy calls it as stat(sample, axis=...): a number or an array
    n_resamples: int = 10000,
    confidence: float = 0.95,
    seed: int = 0,
    method: str = "percentile",
) -> tuple[float, float]:
    """Bootstrap confidence interval of ``stat`` over ``samples`` (``scipy.stats.bootstrap``).

    Non-finite samples (NaN / None) are dropped. No sample → ``(nan, nan)``; one
    sample or constant samples → ``(v, v)`` with ``v = stat(samples)``. ``method``
    is ``"percentile"`` (default: robust with the handful of seeds a sweep has) or
    ``"BCa"`` (falls back to percentile if BCa is undefined). Deterministic for a
    given ``seed``."""
    x = _finite(samples)
    if x.size == 0:
        return (math.nan, math.nan)
    if x.size == 1 or np.all(x == x[0]):
        v = float(stat(x))
        return (v, v)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sps.bootstrap(
            (x,), stat, n_resamples=n_resamples, confidence_level=confidence,
            method=method, rng=np.random.default_rng(seed),
        )
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if not (math.isfinite(lo) and math.isfinite(hi)) and method.lower() != "percentile":
            res = sps.bootstrap(
                (x,), stat, n_resamples=n_resamples, confidence_level=confidence,
                method="percentile", rng=np.random.default_rng(seed),
            )
            lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return (lo, hi)


def bootstrap_diff_ci(
    a: Any, b: Any, n_resamples: int = 10000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap CI of ``mean(a) - mean(b)`` for independent samples
    (each resampled separately). Degenerate cases as in :func:`bootstrap_ci`."""
    x, y = _finite(a), _finite(b)
    if x.size == 0 or y.size == 0:
        return (math.nan, math.nan)
    d = float(x.mean() - y.mean())
    if np.all(x == x[0]) and np.all(y == y[0]):
        return (d, d)

    def diff(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray | float:  # per resample, or one
        return np.mean(u, axis=axis) - np.mean(v, axis=axis)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sps.bootstrap(
            (x, y), diff, n_resamples=n_resamples, confidence_level=confidence,
            method="percentile", paired=False, rng=np.random.default_rng(seed),
        )
    return (float(res.confidence_interval.low), float(res.confidence_interval.high))


def _curve_ci(mat: np.ndarray, n_resamples: int, confidence: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-column percentile bootstrap CI of the mean over rows (seeds), in one call."""
    mean = mat.mean(axis=0)
    if mat.shape[0] < 2:
        return mean.copy(), mean.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sps.bootstrap(
            (mat,), np.mean, axis=0, n_resamples=n_resamples, confidence_level=confidence,
            method="percentile", rng=np.random.default_rng(seed),
        )
    lo = np.asarray(res.confidence_interval.low, dtype=float)
    hi = np.asarray(res.confidence_interval.high, dtype=float)
    const = np.all(mat == mat[0], axis=0)
    lo[const], hi[const] = mean[const], mean[const]
    return lo, hi


def welch(a: Any, b: Any) -> dict[str, float]:
    """Welch's t-test (``scipy.stats.ttest_ind(a, b, equal_var=False)``) on the finite
    values of ``a`` and ``b``. Fewer than 2 samples on either side → ``t = p = NaN``
    (scipy also gives NaN when both samples are constant)."""
    x, y = _finite(a), _finite(b)
    out = {"t": math.nan, "p": math.nan, "n_a": int(x.size), "n_b": int(y.size),
           "mean_a": float(x.mean()) if x.size else math.nan,
           "mean_b": float(y.mean()) if y.size else math.nan}
    if x.size < 2 or y.size < 2:
        return out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = sps.ttest_ind(x, y, equal_var=False)
    out["t"], out["p"] = float(res.statistic), float(res.pvalue)
    return out


def moving_average(x: Any, window: int = VALUE_WINDOW) -> np.ndarray:
    """Trailing moving average over the last ``window`` entries, ignoring NaN; an
    entry is NaN only if its whole window is NaN (the first windows are partial)."""
    x = np.asarray(x, dtype=float)
    valid = np.isfinite(x)
    cs = np.concatenate([[0.0], np.cumsum(np.where(valid, x, 0.0))])
    ck = np.concatenate([[0], np.cumsum(valid)])
    idx = np.arange(1, x.size + 1)
    start = np.maximum(0, idx - window)
    s, k = cs[idx] - cs[start], ck[idx] - ck[start]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(k > 0, s / np.maximum(k, 1), np.nan)


def block_means(success: ArrayLike, block: int = 100) -> np.ndarray:
    """A run's success in consecutive blocks of ``block`` training episodes (the last, partial block is
    dropped): the authors' curve, whose test process plays a block of greedy episodes per point."""
    su = np.asarray(success, dtype=float)
    whole = len(su) // block
    return su[: whole * block].reshape(whole, block).mean(axis=1)
