"""The one classifier and its cross-validation, on arrays only: folds grouped by episode (no episode is in
a fold's training and test rows at once), a standardised logistic regression, and each score's mean over
the folds with a 95 % bootstrap interval over the test episodes.

The interval resamples each test fold's episodes (with replacement, the fitted models held fixed) and
takes the percentiles of the mean over the folds: every resampled score is a score of real rows, so the
interval stays within the metric's bounds, [0, 1], as a t-interval over a handful of folds does not."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import balanced_accuracy_score, roc_auc_score
from sklearn.model_selection import StratifiedGroupKFold
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler

from introspect.records import JSONRecord, optional_field

AUROC, BALANCED_ACCURACY = "auroc", "balanced_accuracy"
METRICS = (AUROC, BALANCED_ACCURACY)
CI_LEVEL = 0.95
BOOTSTRAP_RESAMPLES = 1000
INTERVAL = f"{CI_LEVEL:.0%} bootstrap interval over the test episodes"
T_INTERVAL = f"{CI_LEVEL:.0%} t-interval over the folds"  # what scores made before the bootstrap hold
MAX_ITER = 1000  # lbfgs iterations: standardised inputs converge in a few hundred


Folds = list[tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Score(JSONRecord):
    """One cell of a table: a metric's mean over the test folds, its interval (``interval`` says which:
    :data:`INTERVAL`; None, a score made before it, :data:`T_INTERVAL`), each fold's value, what chance
    scores and (if measured) the mean of the same classifier on labels permuted across episodes."""

    metric: str
    mean: float
    ci_low: float
    ci_high: float
    folds: list[float]
    chance: float
    permuted: float | None
    rows: int
    episodes: int
    unconverged: int = 0  # fits (of the folds and the control) that stopped at MAX_ITER before converging
    interval: str | None = optional_field()

    @property
    def interval_text(self) -> str:
        return self.interval or T_INTERVAL


@dataclass(frozen=True)
class FoldTest:
    """A test fold's rows as its metric reads them: the labels, the prediction (AUROC: the positive class's
    score; balanced accuracy: the predicted class) and each row's episode."""

    y: np.ndarray
    prediction: np.ndarray
    groups: np.ndarray


def grouped_folds(labels: np.ndarray, groups: np.ndarray, n_splits: int, seed: int) -> Folds:
    """``n_splits`` (train rows, test rows) folds, each group (episode) wholly on one side, stratified by
    ``labels`` as far as the groups allow. ValueError if a class has fewer groups than ``n_splits``."""
    labels, groups = np.asarray(labels), np.asarray(groups)
    for k in np.unique(labels):
        have = len(np.unique(groups[labels == k]))
        if have < n_splits:
            raise ValueError(f"class {k} is in {have} episode(s), fewer than the {n_splits} folds")
    cv = StratifiedGroupKFold(n_splits=n_splits, shuffle=True, random_state=seed)
    return [(train, test) for train, test in cv.split(np.zeros(len(labels)), labels, groups)]


def classifier(seed: int) -> Pipeline:
    """The one classifier: standardised inputs, logistic regression, classes weighted by their frequency."""
    return make_pipeline(StandardScaler(), LogisticRegression(max_iter=MAX_ITER, class_weight="balanced",
                                                              random_state=seed))


def _metric(metric: str, y: np.ndarray, prediction: np.ndarray) -> float:
    if metric == AUROC:
        if len(np.unique(y)) < 2:
            return float("nan")  # a test fold of one class has no AUROC
        return float(roc_auc_score(y, prediction))
    return float(balanced_accuracy_score(y, prediction))


def fold_tests(x: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: Folds, metric: str,
               seed: int) -> tuple[list[FoldTest], int]:
    """The classifier fitted on each fold's training rows, its predictions on the test rows (AUROC: ``y`` is 0/1
    and 1 is the positive class), and how many of the fits stopped at :data:`MAX_ITER` unconverged."""
    out, unconverged = [], 0
    for train, test in folds:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            model = classifier(seed).fit(x[train], y[train])
        unconverged += any(issubclass(w.category, ConvergenceWarning) for w in caught)
        proba = model.predict_proba(x[test])
        prediction = proba[:, 1] if metric == AUROC else model.classes_[np.argmax(proba, axis=1)]
        out.append(FoldTest(y[test], prediction, groups[test]))
    return out, unconverged


def fold_scores(x: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: Folds, metric: str,
                seed: int) -> tuple[np.ndarray, int]:
    """Each fold's score of :func:`fold_tests`, and how many of the fits stopped unconverged."""
    tests, unconverged = fold_tests(x, y, groups, folds, metric, seed)
    return np.array([_metric(metric, t.y, t.prediction) for t in tests]), unconverged


def _episode_weights(groups: np.ndarray, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each row's episode as an index (0..E-1), and ``n`` resamples of the E episodes as multiplicities (n × E)."""
    ids, index = np.unique(groups, return_inverse=True)
    draws = rng.integers(0, len(ids), size=(n, len(ids)))
    counts = np.zeros((n, len(ids)))
    np.add.at(counts, (np.arange(n)[:, None], draws), 1.0)
    return index, counts


def _resampled_auroc(t: FoldTest, index: np.ndarray, w: np.ndarray) -> np.ndarray:
    """AUROC on each resample of the fold's episodes: with ``pairs[e, f]`` the positive rows of episode e
    scored above the negative rows of f (ties count a half), it is w C wᵀ over the weighted pair count."""
    n_ep = w.shape[1]
    pos, neg = t.y == 1, t.y == 0
    sp, ep = t.prediction[pos], index[pos]
    pairs = np.zeros((n_ep, n_ep))
    for f in np.unique(index[neg]):
        sf = np.sort(t.prediction[neg & (index == f)])
        below = np.searchsorted(sf, sp, "left") + 0.5 * (np.searchsorted(sf, sp, "right")
                                                         - np.searchsorted(sf, sp, "left"))
        pairs[:, f] = np.bincount(ep, weights=below, minlength=n_ep)
    n_pos, n_neg = np.bincount(ep, minlength=n_ep), np.bincount(index[neg], minlength=n_ep)
    with np.errstate(invalid="ignore", divide="ignore"):
        return ((w @ pairs) * w).sum(axis=1) / ((w @ n_pos) * (w @ n_neg))


def _resampled_balanced_accuracy(t: FoldTest, index: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Balanced accuracy on each resample: the mean over the classes present of each class's weighted recall."""
    classes = np.unique(t.y)
    rows = np.stack([np.bincount(index, weights=(t.y == k).astype(float), minlength=w.shape[1]) for k in classes], 1)
    hits = np.stack([np.bincount(index, weights=((t.y == k) & (t.prediction == k)).astype(float),
                                 minlength=w.shape[1]) for k in classes], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nanmean((w @ hits) / np.where(w @ rows > 0, w @ rows, np.nan), axis=1)


def bootstrap_interval(metric: str, tests: list[FoldTest], seed: int,
                       n: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """:data:`INTERVAL`: the percentiles of the mean over the folds (those defined) of each fold's score on its
    episodes resampled; (NaN, NaN) when no resample scores."""
    rng = np.random.default_rng(seed)
    resampled = _resampled_auroc if metric == AUROC else _resampled_balanced_accuracy
    per_fold = []
    for t in tests:
        index, w = _episode_weights(t.groups, rng, n)
        per_fold.append(resampled(t, index, w))
    values = np.stack(per_fold, axis=1)
    defined = np.isfinite(values).any(axis=1)
    if not defined.any():
        return float("nan"), float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        means = np.nanmean(values[defined], axis=1)
    lo, hi = np.percentile(means, [100 * (1 - CI_LEVEL) / 2, 100 * (1 + CI_LEVEL) / 2])
    return float(np.clip(lo, 0.0, 1.0)), float(np.clip(hi, 0.0, 1.0))


def detector_tests(score: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: Folds) -> list[FoldTest]:
    """A score read as it is (higher: more likely class 1) on each fold's test rows: no fitting and no
    threshold, on the same rows the classifiers are tested on."""
    return [FoldTest(y[test], score[test], groups[test]) for _, test in folds]


def permuted_labels(y: np.ndarray, groups: np.ndarray, seed: int) -> np.ndarray:
    """A control label independent of the inputs: a label constant within each group (an episode's outcome,
    its noise level) is shuffled across the groups, so each episode keeps one label; any other is shuffled
    across rows."""
    rng = np.random.default_rng(seed)
    y, groups = np.asarray(y), np.asarray(groups)
    ids, first, inverse = np.unique(groups, return_index=True, return_inverse=True)
    if np.array_equal(y, y[first][inverse]):
        return y[first][rng.permutation(len(ids))][inverse]
    return y[rng.permutation(len(y))]


def chance(metric: str, y: np.ndarray) -> float:
    """What a classifier that knows nothing scores: AUROC 0.5, balanced accuracy 1 / classes."""
    return 0.5 if metric == AUROC else 1.0 / len(np.unique(y))


def summarise(tests: list[FoldTest], metric: str, chance_level: float, permuted: np.ndarray | None, seed: int,
              unconverged: int = 0) -> Score:
    """The mean of the folds' scores (those defined) and its :func:`bootstrap_interval`."""
    values = np.array([_metric(metric, t.y, t.prediction) for t in tests])
    v = values[np.isfinite(values)]
    mean = float(v.mean()) if len(v) else float("nan")
    lo, hi = bootstrap_interval(metric, tests, seed)
    perm = None
    if permuted is not None and np.isfinite(permuted).any():
        perm = round(float(np.nanmean(permuted)), 4)
    rows = sum(len(t.y) for t in tests)
    episodes = len(np.unique(np.concatenate([t.groups for t in tests]))) if tests else 0
    return Score(metric=metric, mean=round(mean, 4), ci_low=round(lo, 4), ci_high=round(hi, 4),
                 folds=[round(float(f), 4) for f in values], chance=round(chance_level, 4), permuted=perm,
                 rows=int(rows), episodes=int(episodes), unconverged=int(unconverged), interval=INTERVAL)


def cross_validated(x: np.ndarray, y: np.ndarray, groups: np.ndarray, metric: str, n_splits: int, seed: int,
                    permuted: bool) -> Score:
    """The classifier's score on ``x`` for ``y`` with folds grouped by ``groups``; with ``permuted``, also on
    :func:`permuted_labels` (the same folds)."""
    folds = grouped_folds(y, groups, n_splits, seed)
    tests, unconverged = fold_tests(x, y, groups, folds, metric, seed)
    control = None
    if permuted:
        control, more = fold_scores(x, permuted_labels(y, groups, seed), groups, folds, metric, seed)
        unconverged += more
    return summarise(tests, metric, chance(metric, y), control, seed, unconverged)


def detector(score: np.ndarray, y: np.ndarray, groups: np.ndarray, n_splits: int, seed: int) -> Score:
    """A score's AUROC for 0/1 labels ``y`` on the folds :func:`cross_validated` would use."""
    folds = grouped_folds(y, groups, n_splits, seed)
    return summarise(detector_tests(score, y, groups, folds), AUROC, 0.5, None, seed)
