"""The one classifier and its cross-validation, on arrays only: folds grouped by episode (no episode is in
a fold's training and test rows at once), a standardised logistic regression, and each score's mean over
the folds with a 95 % t-interval."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats
from sklearn.exceptions import ConvergenceWarning
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import balanced_accuracy_score, roc_auc_score
from sklearn.model_selection import StratifiedGroupKFold
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler

from introspect.records import JSONRecord

AUROC, BALANCED_ACCURACY = "auroc", "balanced_accuracy"
METRICS = (AUROC, BALANCED_ACCURACY)
CI_LEVEL = 0.95
MAX_ITER = 1000  # lbfgs iterations: standardised inputs converge in a few hundred


Folds = list[tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Score(JSONRecord):
    """One cell of a table: a metric's mean over the test folds, its 95 % t-interval over the folds (the
    folds share training rows, so the interval is approximate), each fold's value, what chance scores and
    (if measured) the mean of the same classifier on labels permuted across episodes."""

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


def _metric(metric: str, y: np.ndarray, proba: np.ndarray, classes: np.ndarray) -> float:
    if metric == AUROC:
        if len(np.unique(y)) < 2:
            return float("nan")  # a test fold of one class has no AUROC
        return float(roc_auc_score(y, proba[:, 1]))
    return float(balanced_accuracy_score(y, classes[np.argmax(proba, axis=1)]))


def fold_scores(x: np.ndarray, y: np.ndarray, folds: Folds, metric: str, seed: int) -> tuple[np.ndarray, int]:
    """The classifier fitted on each fold's training rows, scored on its test rows (AUROC: ``y`` is 0/1 and
    1 is the positive class), and how many of the fits stopped at :data:`MAX_ITER` unconverged."""
    out, unconverged = [], 0
    for train, test in folds:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            model = classifier(seed).fit(x[train], y[train])
        unconverged += any(issubclass(w.category, ConvergenceWarning) for w in caught)
        out.append(_metric(metric, y[test], model.predict_proba(x[test]), model.classes_))
    return np.array(out), unconverged


def detector_scores(score: np.ndarray, y: np.ndarray, folds: Folds) -> np.ndarray:
    """AUROC of a score read as it is (higher: more likely class 1) on each fold's test rows: no fitting and
    no threshold, on the same rows the classifiers are tested on."""
    return np.array([float(roc_auc_score(y[test], score[test])) if len(np.unique(y[test])) == 2
                     else float("nan") for _, test in folds])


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


def summarise(values: np.ndarray, metric: str, chance_level: float, permuted: np.ndarray | None, rows: int,
              episodes: int, unconverged: int = 0) -> Score:
    """The mean of the folds' values (those defined) and its t-interval."""
    v = values[np.isfinite(values)]
    mean = float(v.mean()) if len(v) else float("nan")
    half = float(stats.t.ppf(0.5 + CI_LEVEL / 2, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 \
        else float("nan")
    perm = None
    if permuted is not None and np.isfinite(permuted).any():
        perm = round(float(np.nanmean(permuted)), 4)
    return Score(metric=metric, mean=round(mean, 4), ci_low=round(mean - half, 4), ci_high=round(mean + half, 4),
                 folds=[round(float(f), 4) for f in values], chance=round(chance_level, 4), permuted=perm,
                 rows=int(rows), episodes=int(episodes), unconverged=int(unconverged))


def cross_validated(x: np.ndarray, y: np.ndarray, groups: np.ndarray, metric: str, n_splits: int, seed: int,
                    permuted: bool) -> Score:
    """The classifier's score on ``x`` for ``y`` with folds grouped by ``groups``; with ``permuted``, also on
    :func:`permuted_labels` (the same folds)."""
    folds = grouped_folds(y, groups, n_splits, seed)
    values, unconverged = fold_scores(x, y, folds, metric, seed)
    control = None
    if permuted:
        control, more = fold_scores(x, permuted_labels(y, groups, seed), folds, metric, seed)
        unconverged += more
    return summarise(values, metric, chance(metric, y), control, len(y), len(np.unique(groups)), unconverged)


def detector(score: np.ndarray, y: np.ndarray, groups: np.ndarray, n_splits: int, seed: int) -> Score:
    """A score's AUROC for 0/1 labels ``y`` on the folds :func:`cross_validated` would use."""
    folds = grouped_folds(y, groups, n_splits, seed)
    return summarise(detector_scores(score, y, folds), AUROC, 0.5, None, len(y), len(np.unique(groups)))
