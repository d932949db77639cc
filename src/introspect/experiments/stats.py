"""Statistics over finished choreographer runs (SPEC §7).

A run directory holds ``eval.csv`` (``episode,success``) and ``train.csv``
(``episode,reward,success,value_approach,value_grasp,value_retract,behaviours``).
:func:`summarize_sweep` turns a sweep's run directories into one
JSON-serialisable summary (NaN → ``None``) that :mod:`introspect.experiments.report`
renders; :mod:`introspect.experiments.claims` sets its numbers beside the paper's.

Conventions used throughout (also stated in the report):

* "over seeds" statistics treat every seed (run) as one sample; ``std`` is the
  sample standard deviation (``ddof=1``; 0 for a single seed);
* 95 % confidence intervals are percentile bootstrap intervals
  (``scipy.stats.bootstrap``, 10 000 resamples, fixed seed, so the summary is
  deterministic); with a single sample or constant samples the interval
  collapses to ``(value, value)``; with no finite sample it is ``(NaN, NaN)``;
* success is a fraction in [0, 1]; "gains" over BBRL are differences of
  fractions (the report prints them in percentage points);
* episodes-to-80 % is read off the *mean* success curve over seeds (first
  evaluation episode where it is ≥ the threshold); its CI is over the per-seed
  episodes-to-80 % of the seeds that reached it (seeds that never reach the
  threshold count as missing; ``n_reached`` says how many did);
* a seed is *locked* (:func:`seed_outcome`) when its own evaluation curve never
  reaches the threshold and, over its last 10 % of training episodes (at least
  50), one behaviour sequence other than the fixed order ``0-1-2`` makes up
  ≥ 90 % of the episodes: it settled on a wrong order and stopped exploring.
"""

from __future__ import annotations

import csv
import json
import math
import re
import warnings
from collections import Counter
from dataclasses import dataclass, field
from functools import reduce
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from scipy import stats as sps

from introspect.choreographer import VARIANTS
from introspect.env import BEHAVIOURS
from introspect.rundir import CONFIG_FILE, EVAL_CSV, FAILED_FILE, RESULT_FILE, TRAIN_CSV

__all__ = [
    "BASELINE",
    "CONTROL",
    "DECISION_POINTS",
    "FIXED_ORDER",
    "LOCK_RULE",
    "RunCurves",
    "RunLoadError",
    "VALUE_WINDOW",
    "VARIANT_LABELS",
    "VARIANT_ORDER",
    "bootstrap_ci",
    "bootstrap_diff_ci",
    "episodes_to_reach",
    "is_locked",
    "load_run",
    "moving_average",
    "noise_key",
    "run_failure",
    "seed_outcome",
    "summarize_group",
    "summarize_sweep",
    "to_jsonable",
    "vae_collapsed",
    "vae_health",
    "welch",
]

SCHEMA_VERSION = 1
BASELINE = "bbrl"
CONTROL = "bbrl_scaled"  # our scaling control (not in the paper): bbrl with fc2 standardised
VARIANT_ORDER: tuple[str, ...] = VARIANTS  # the report's order
VARIANT_LABELS: dict[str, str] = {
    "bbrl": "BBRL (baseline)",
    "bbrl_scaled": "control: BBRL, scaled fc2",
    "means_fe": "2A: means + FE",
    "means": "2B: means",
    "means_logvar": "2C: means + log-var",
    "sample": "2D: sample",
}
DECISION_POINTS: tuple[str, ...] = BEHAVIOURS  # the choreographer decides at the start of each
VALUE_WINDOW = 50
_EPS = 1e-9  # tolerance for "mean curve >= threshold" (0.8 stored as 0.7999999...)
_CURVE_DECIMALS = 6
_MAX_CURVE_POINTS = 500  # value / train curves are subsampled to at most this many points
FIXED_ORDER = "-".join(str(i) for i in range(len(BEHAVIOURS)))  # "0-1-2": approach, grasp, retract
LOCK_TAIL_FRACTION, LOCK_TAIL_MIN, LOCK_SHARE = 0.10, 50, 0.90
LOCK_RULE = (f"a seed is locked when its evaluation success never reaches the threshold and, in its last "
             f"{100 * LOCK_TAIL_FRACTION:g} % of training episodes (at least {LOCK_TAIL_MIN}), one behaviour "
             f"sequence other than the fixed order {FIXED_ORDER} makes up ≥ {100 * LOCK_SHARE:g} % of episodes")


class RunLoadError(ValueError):
    """A run directory's CSV files are missing or malformed."""


# --------------------------------------------------------------------------- loading


@dataclass
class RunCurves:
    """One run's curves. ``train_values`` is N×3 (approach, grasp, retract), NaN where
    the decision point was not reached."""

    run_dir: str
    eval_episodes: np.ndarray
    eval_success: np.ndarray
    train_episodes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    train_reward: np.ndarray = field(default_factory=lambda: np.zeros(0))
    train_success: np.ndarray = field(default_factory=lambda: np.zeros(0))
    train_values: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    train_behaviours: list[str] = field(default_factory=list)


def _float(text: str | None, what: str, allow_empty: bool = False) -> float:
    text = (text or "").strip()
    if text == "":
        if allow_empty:
            return math.nan
        raise RunLoadError(f"empty {what}")
    try:
        return float(text)
    except ValueError:
        raise RunLoadError(f"{what} is not a number: {text!r}") from None


def _read_rows(path: Path, required: Sequence[str]) -> list[dict[str, str]]:
    """The rows of a CSV file; a row with more or fewer fields than the header (a file cut
    mid-line, a stray comma) is an error, never read as empty cells."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            missing = [c for c in required if c not in header]
            if missing:
                raise RunLoadError(f"{path}: missing column(s) {', '.join(missing)}")
            rows = []
            for r in reader:
                if None in r or None in r.values():
                    n = sum(v is not None for k, v in r.items() if k is not None) + len(r.get(None) or [])
                    raise RunLoadError(f"{path}: line {reader.line_num} has {n} fields, the header {len(header)} "
                                       "(cut short?)")
                rows.append(r)
            return rows
    except UnicodeDecodeError:
        raise RunLoadError(f"{path}: not a text CSV file") from None
    except csv.Error as exc:
        raise RunLoadError(f"{path}: not a CSV file ({exc})") from None


def _dedupe_sorted(episodes: np.ndarray) -> np.ndarray:
    """Indices that sort by episode, keeping the *last* row of a repeated episode
    (a resumed run may re-write a row)."""
    last: dict[int, int] = {}
    for i, e in enumerate(episodes.tolist()):
        last[int(e)] = i
    return np.array([last[e] for e in sorted(last)], dtype=np.int64)


def load_run(run_dir: str | Path) -> RunCurves:
    """Read ``eval.csv`` (required) and ``train.csv`` (optional) of one run.

    Rows are sorted by episode; a repeated episode keeps its last row. Raises
    :class:`RunLoadError` when ``eval.csv`` is missing, empty or malformed."""
    run_dir = Path(run_dir)
    eval_path = run_dir / EVAL_CSV
    if not eval_path.is_file():
        raise RunLoadError(f"{run_dir}: missing eval.csv")
    ours = (run_dir / CONFIG_FILE).exists()  # a train-choreographer run: it must be whole
    if ours:
        for name in (EVAL_CSV, TRAIN_CSV):
            if (run_dir / name).is_file() and not _ends_with_newline(run_dir / name):
                raise RunLoadError(f"{run_dir}: incomplete: {name} does not end with a full line (cut short?)")
    rows = _read_rows(eval_path, ("episode", "success"))
    if not rows:
        raise RunLoadError(f"{eval_path}: no evaluation rows")
    ep = np.array([int(_float(r["episode"], f"{eval_path} episode")) for r in rows], dtype=np.int64)
    su = np.array([_float(r["success"], f"{eval_path} success") for r in rows], dtype=float)
    if np.any(~np.isfinite(su)) or np.any((su < 0) | (su > 1)):
        raise RunLoadError(f"{eval_path}: success must be a fraction in [0, 1]")
    order = _dedupe_sorted(ep)
    run = RunCurves(str(run_dir), ep[order], su[order])

    train_path = run_dir / TRAIN_CSV
    if train_path.is_file():
        cols = ("episode", "reward", "success", "value_approach", "value_grasp", "value_retract")
        trows = _read_rows(train_path, cols)
        if trows:
            tep = np.array([int(_float(r["episode"], f"{train_path} episode")) for r in trows], dtype=np.int64)
            rew = np.array([_float(r["reward"], f"{train_path} reward", True) for r in trows])
            tsu = np.array([_float(r["success"], f"{train_path} success", True) for r in trows])
            val = np.array(
                [[_float(r[f"value_{d}"], f"{train_path} value_{d}", True) for d in DECISION_POINTS] for r in trows],
                dtype=float,
            ).reshape(-1, 3)
            beh = [(r.get("behaviours") or "").strip() for r in trows]
            o = _dedupe_sorted(tep)
            run.train_episodes, run.train_reward, run.train_success = tep[o], rew[o], tsu[o]
            run.train_values = val[o]
            run.train_behaviours = [beh[i] for i in o]
    if ours:
        problem = incomplete_reason(run_dir, run)
        if problem is not None:
            raise RunLoadError(f"{run_dir}: incomplete: {problem}")
    return run


def promised_evaluations(episodes: int, eval_every: int) -> list[int]:
    """The evaluation episodes of a run of ``episodes`` (train_choreographer: every ``eval_every``
    episodes and after the last)."""
    return sorted(set(range(eval_every, episodes + 1, eval_every)) | {episodes})


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() == 0:
            return False
        f.seek(-1, 2)
        return f.read(1) == b"\n"


def incomplete_reason(run_dir: str | Path, run: RunCurves) -> str | None:
    """Why a train-choreographer run (a folder with ``config.json``) is not whole, or None: its
    ``eval.csv`` must hold exactly the evaluations and its ``train.csv`` exactly the training episodes
    its config promises, both ending with a full line, and its last evaluation must be the final
    success its ``result.json`` states."""
    run_dir = Path(run_dir)
    try:
        cfg = json.loads((run_dir / CONFIG_FILE).read_text())
    except (OSError, ValueError) as exc:
        return f"config.json is unreadable ({str(exc)[:100]})"
    if not isinstance(cfg, dict):
        return f"config.json holds a JSON {type(cfg).__name__}, not a run config"
    n, every = cfg.get("episodes"), cfg.get("eval_every")
    if type(n) is not int or type(every) is not int or n <= 0 or every <= 0:
        return f"config.json promises no episode count (episodes {n!r}, eval_every {every!r})"
    for name in (EVAL_CSV, TRAIN_CSV):
        path = run_dir / name
        if not path.is_file():
            return f"no {name}"
        if not _ends_with_newline(path):
            return f"{name} does not end with a full line (cut short?)"
    promised = promised_evaluations(n, every)
    got = [int(e) for e in run.eval_episodes]
    if got != promised:
        return (f"eval.csv holds {len(got)} of the {len(promised)} evaluations config.json promises "
                f"({n} episodes, one every {every}){'' if set(got) <= set(promised) else '; and others'}")
    tep = [int(e) for e in run.train_episodes]
    if tep != list(range(1, n + 1)):
        return f"train.csv holds {len(tep)} of the {n} training episodes config.json promises"
    result = run_dir / RESULT_FILE
    if result.exists():
        try:
            res = json.loads(result.read_text())
        except (OSError, ValueError):
            return "result.json is unreadable"
        final = res.get("final_success") if isinstance(res, dict) else None
        if not isinstance(final, (int, float)) or abs(float(final) - float(run.eval_success[-1])) > 1e-5:
            return f"eval.csv ends at {run.eval_success[-1]:g}, result.json's final success is {final!r}"
    return None


def run_failure(run_dir: str | Path) -> str | None:
    """Why a run counts as failed (a ``FAILED`` file's message, or no ``eval.csv``), else None."""
    run_dir = Path(run_dir)
    failed = run_dir / FAILED_FILE
    if (run_dir / RESULT_FILE).exists():
        failed = run_dir / ".no-such-file"  # finished after an earlier failure: the finish counts
    elif (run_dir / CONFIG_FILE).exists():  # a real run folder that has not finished
        if not failed.exists():
            return "incomplete (no result.json): still running or killed"
    if failed.exists():
        try:
            msg = failed.read_text(errors="replace").strip()
        except OSError:
            msg = ""
        return msg.splitlines()[0][:500] if msg else "FAILED (no message)"
    if not (run_dir / EVAL_CSV).is_file():
        return "missing eval.csv" if run_dir.is_dir() else "run directory missing"
    return None


# --------------------------------------------------------------------------- primitives


def episodes_to_reach(episodes: Sequence[float], mean_curve: Sequence[float], threshold: float = 0.8) -> int | None:
    """First evaluation episode at which ``mean_curve >= threshold`` (within 1e-9); None if never."""
    ep = np.asarray(episodes)
    curve = np.asarray(mean_curve, dtype=float)
    if ep.shape != curve.shape:
        raise ValueError("episodes and mean_curve must have the same length")
    hit = np.flatnonzero(np.isfinite(curve) & (curve >= threshold - _EPS))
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
    return bool(seq is not None and seq != FIXED_ORDER and share >= LOCK_SHARE - _EPS)


def seed_outcome(run: RunCurves, episodes: Sequence[float], success: Sequence[float],
                 threshold: float = 0.8) -> dict[str, Any]:
    """One seed's outcome: did its own evaluation curve (``success`` at ``episodes``) reach
    ``threshold``, and is it locked (:func:`is_locked`)?"""
    e = episodes_to_reach(episodes, success, threshold)
    seq, share, k = dominant_sequence(run.train_behaviours)
    return {"reached": e is not None, "episodes_to_threshold": e,
            "locked": is_locked(run.train_behaviours, e is not None),
            "tail_sequence": seq, "tail_share": share, "tail_episodes": k}


def _finite(samples: Any) -> np.ndarray:
    x = np.asarray([math.nan if v is None else v for v in np.ravel(np.asarray(samples, dtype=object))], dtype=float)
    return x[np.isfinite(x)]


def bootstrap_ci(
    samples: Any,
    stat: Callable = np.mean,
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

    def diff(u, v, axis=-1):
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


def to_jsonable(obj: Any) -> Any:
    """Recursively convert numpy scalars/arrays, tuples and paths; NaN/inf → None."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _arr(values: Any) -> np.ndarray:
    """JSON list (None = missing) → float array with NaN."""
    return np.asarray([math.nan if v is None else v for v in values], dtype=float)


def _rounded(x: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(x, dtype=float), _CURVE_DECIMALS)


def _stat_block(samples: Any, n_resamples: int, seed: int) -> dict[str, Any]:
    """mean, sample std, bootstrap CI and the per-seed values (NaN seeds excluded from stats)."""
    raw = np.asarray(samples, dtype=float)
    x = raw[np.isfinite(raw)]
    lo, hi = bootstrap_ci(x, n_resamples=n_resamples, seed=seed)
    return {
        "mean": float(x.mean()) if x.size else math.nan,
        "std": float(x.std(ddof=1)) if x.size > 1 else (0.0 if x.size else math.nan),
        "ci": [lo, hi],
        "n": int(x.size),
        "per_seed": raw.tolist(),
    }


# --------------------------------------------------------------------------- groups


def summarize_group(
    runs: list[RunCurves],
    threshold: float = 0.8,
    n_resamples: int = 10000,
    seed: int = 0,
    window: int = VALUE_WINDOW,
) -> dict[str, Any]:
    """Summary of one variant's seeds (already JSON-serialisable).

    Eval curves are aligned on the evaluation episodes common to all seeds;
    train curves are truncated to the shortest seed. Keys: ``n_seeds``,
    ``run_dirs``, ``eval_episodes``, ``success_mean/std/ci_low/ci_high`` (per eval
    point, over seeds), ``threshold``, ``episodes_to_threshold`` (mean curve; None
    if never), ``episodes_to_threshold_seeds`` (per seed, never-reached seeds
    missing), ``final_success`` and ``mean_success`` (blocks with mean, std, ci,
    n, per_seed), ``state_values`` (one block per decision point: each seed's mean
    of ``value_*`` over training), ``value_curves`` and ``train_curves``
    (mean over seeds of each seed's trailing moving average, ``window`` episodes,
    subsampled to at most 500 points; ``episodes`` gives their x values),
    ``success_per_seed`` (each seed's eval curve on ``eval_episodes``) and
    ``seed_outcomes`` (how many seeds reached the threshold on their own curve and
    how many are locked, :data:`LOCK_RULE`; ``per_seed`` from :func:`seed_outcome`).
    """
    if not runs:
        raise ValueError("summarize_group needs at least one run")
    common = reduce(np.intersect1d, [r.eval_episodes for r in runs])
    if common.size == 0:
        raise ValueError("the runs share no evaluation episode")
    mat = np.stack([r.eval_success[np.searchsorted(r.eval_episodes, common)] for r in runs])
    n = mat.shape[0]
    mean = mat.mean(axis=0)
    std = mat.std(axis=0, ddof=1) if n > 1 else np.zeros_like(mean)
    lo, hi = _curve_ci(mat, n_resamples, 0.95, seed)

    per_seed_ep = [episodes_to_reach(common, row, threshold) for row in mat]
    outcomes = [seed_outcome(r, common, row, threshold) for r, row in zip(runs, mat)]
    reached = np.array([e for e in per_seed_ep if e is not None], dtype=float)
    ep_lo, ep_hi = bootstrap_ci(reached, n_resamples=n_resamples, seed=seed)

    values = np.full((n, len(DECISION_POINTS)), np.nan)
    for i, r in enumerate(runs):
        for k in range(len(DECISION_POINTS)):
            col = r.train_values[:, k] if r.train_values.size else np.zeros(0)
            col = col[np.isfinite(col)]
            if col.size:
                values[i, k] = col.mean()

    n_train = min(r.train_episodes.size for r in runs)
    value_curves: dict[str, Any] = {"window": window, "episodes": [], **{d: [] for d in DECISION_POINTS}}
    train_curves: dict[str, Any] = {"window": window, "episodes": [], "reward": [], "success": []}
    if n_train > 0:
        # every `stride`-th episode of the (already smoothed) curves, always keeping the last one
        stride = max(1, math.ceil(n_train / _MAX_CURVE_POINTS))
        keep = np.unique(np.append(np.arange(0, n_train, stride), n_train - 1))

        def avg(rows: list[np.ndarray]) -> np.ndarray:
            m = np.stack([moving_average(x[:n_train], window) for x in rows])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                return _rounded(np.nanmean(m, axis=0))[keep]

        eps = runs[0].train_episodes[:n_train][keep]
        value_curves["episodes"] = eps
        train_curves["episodes"] = eps
        for k, d in enumerate(DECISION_POINTS):
            value_curves[d] = avg([r.train_values[:, k] for r in runs])
        train_curves["reward"] = avg([r.train_reward for r in runs])
        train_curves["success"] = avg([r.train_success for r in runs])

    out = {
        "n_seeds": n,
        "run_dirs": [r.run_dir for r in runs],
        "eval_episodes": common,
        "success_mean": _rounded(mean),
        "success_std": _rounded(std),
        "success_ci_low": _rounded(lo),
        "success_ci_high": _rounded(hi),
        "success_per_seed": _rounded(mat),
        "threshold": threshold,
        "episodes_to_threshold": episodes_to_reach(common, mean, threshold),
        "episodes_to_threshold_seeds": {
            "per_seed": per_seed_ep,
            "n_reached": int(reached.size),
            "mean": float(reached.mean()) if reached.size else math.nan,
            "ci": [ep_lo, ep_hi],
            "note": "seeds that never reach the threshold count as missing",
        },
        "seed_outcomes": {
            "n": n,
            "reached": sum(o["reached"] for o in outcomes),
            "locked": sum(o["locked"] is True for o in outcomes),
            "undecided": sum(o["locked"] is None for o in outcomes),
            "rule": LOCK_RULE,
            "per_seed": outcomes,
        },
        "final_success": _stat_block(mat[:, -1], n_resamples, seed),
        "mean_success": _stat_block(mat.mean(axis=1), n_resamples, seed),
        "state_values": {d: _stat_block(values[:, k], n_resamples, seed) for k, d in enumerate(DECISION_POINTS)},
        "value_curves": value_curves,
        "train_curves": train_curves,
        "n_train_episodes": int(n_train),
        "last_eval_episode": int(common[-1]),
    }
    return to_jsonable(out)


# --------------------------------------------------------------------------- sweep


def noise_key(noise: float) -> str:
    """The summary's key for a noise level: ``0.05 → "0.05"``, ``0.1 → "0.1"``, ``0 → "0"``."""
    return f"{float(noise):g}"


def _experiment_number(exp: Any) -> int:
    m = re.search(r"\d+", str(exp))
    if not m:
        raise ValueError(f"cannot read an experiment number from {exp!r}")
    return int(m.group())


def _variant_sort_key(v: str) -> tuple[int, str]:
    return (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else len(VARIANT_ORDER), v)


def _diff_block(a: Any, b: Any, n_resamples: int, seed: int) -> dict[str, Any]:
    x, y = _finite(a), _finite(b)
    d = float(x.mean() - y.mean()) if x.size and y.size else math.nan
    return {"diff": d, "ci": list(bootstrap_diff_ci(x, y, n_resamples=n_resamples, seed=seed))}


def _block(noise: float, groups: dict[str, list[RunCurves]], threshold: float, n_resamples: int, seed: int) -> dict:
    variants = {v: summarize_group(groups[v], threshold, n_resamples, seed)
                for v in sorted(groups, key=_variant_sort_key)}
    welch_res: dict[str, Any] = {}
    diffs: dict[str, Any] = {}
    base = variants.get(BASELINE)
    if base is not None:
        for v, g in variants.items():
            if v == BASELINE:
                continue
            welch_res[v] = welch(_arr(g["mean_success"]["per_seed"]), _arr(base["mean_success"]["per_seed"]))
            e_v, e_b = g["episodes_to_threshold"], base["episodes_to_threshold"]
            diffs[v] = {
                "mean_success_gain": _diff_block(_arr(g["mean_success"]["per_seed"]),
                                                 _arr(base["mean_success"]["per_seed"]), n_resamples, seed),
                "final_success_gain": _diff_block(_arr(g["final_success"]["per_seed"]),
                                                  _arr(base["final_success"]["per_seed"]), n_resamples, seed),
                "state_value_diff": {
                    d: _diff_block(_arr(g["state_values"][d]["per_seed"]),
                                   _arr(base["state_values"][d]["per_seed"]), n_resamples, seed)
                    for d in DECISION_POINTS
                },
                "episodes_to_threshold_diff": (e_v - e_b) if (e_v is not None and e_b is not None) else None,
            }
    welch_ctl: dict[str, Any] = {}
    diffs_ctl: dict[str, Any] = {}
    ctl = variants.get(CONTROL)
    if ctl is not None:  # our scaling control: does a variant's gain survive well-scaled inputs?
        for v, g in variants.items():
            if v in (BASELINE, CONTROL):
                continue
            welch_ctl[v] = welch(_arr(g["mean_success"]["per_seed"]), _arr(ctl["mean_success"]["per_seed"]))
            diffs_ctl[v] = {k: _diff_block(_arr(g[m]["per_seed"]), _arr(ctl[m]["per_seed"]), n_resamples, seed)
                            for k, m in (("mean_success_gain", "mean_success"),
                                         ("final_success_gain", "final_success"))}
    ranked = [v for v in variants if variants[v]["mean_success"]["mean"] is not None]
    best = max(ranked, key=lambda v: (variants[v]["mean_success"]["mean"], -_variant_sort_key(v)[0])) if ranked else None
    return to_jsonable({
        "noise": float(noise),
        "variants": variants,
        "welch_vs_bbrl": welch_res,
        "differences_vs_bbrl": diffs,
        "welch_vs_bbrl_scaled": welch_ctl,
        "differences_vs_bbrl_scaled": diffs_ctl,
        "best_variant_by_mean_success": best,
    })


def summarize_sweep(
    runs_by_key: Mapping[tuple[Any, float, str], Sequence[str | Path]],
    threshold: float = 0.8,
    n_resamples: int = 10000,
    seed: int = 0,
    base: str | Path | None = None,
    unusable: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Summary of a whole sweep, JSON-serialisable (NaN → None), deterministic.

    ``unusable``: run directory → why it is not the run asked for there; such runs are listed
    under ``"failed"`` with that reason and never used.

    With ``base``, run directories are relative to it and recorded as given, so the
    summary does not depend on where the sweep folder lives.

    ``runs_by_key`` maps ``(experiment, noise, variant)`` to run directories;
    ``experiment`` may be ``2``, ``"2"``, ``"exp2"``... Failed runs (a ``FAILED``
    file, no ``eval.csv``, unreadable CSV) are listed under ``"failed"`` and
    excluded. Layout::

        schema_version, threshold, baseline, variant_order, variant_labels,
        decision_points, value_window,
        experiment2: BLOCK | None                 # its lowest noise level (0)
        experiment3: {noise_levels: [...], by_noise: {"0.05": BLOCK, ...}} | None
        experiment<N>: same as experiment3, for any other experiment number
        experiment2_extra_noise: {key: BLOCK}     # only if exp. 2 has >1 noise level
        failed: [{experiment, noise, variant, run_dir, reason}]
        n_runs: {used, failed}

        BLOCK = {noise, variants: {variant: summarize_group(...)},
                 welch_vs_bbrl: {variant: {t, p, n_a, n_b, mean_a, mean_b}},
                 differences_vs_bbrl: {variant: {mean_success_gain: {diff, ci},
                     final_success_gain: {diff, ci},
                     state_value_diff: {approach|grasp|retract: {diff, ci}},
                     episodes_to_threshold_diff}},
                 welch_vs_bbrl_scaled: {variant: ...},      # vs the control, if it was run
                 differences_vs_bbrl_scaled: {variant: {mean_success_gain, final_success_gain}},
                 best_variant_by_mean_success}

    ``vae``, ``sweep_cost``, ``machine`` and ``experiment1`` are added by the pipeline.
    """
    failed: list[dict[str, Any]] = []
    grouped: dict[int, dict[float, dict[str, list[RunCurves]]]] = {}
    keys = sorted(runs_by_key, key=lambda k: (_experiment_number(k[0]), float(k[1]), _variant_sort_key(str(k[2]))))
    used = 0
    for key in keys:
        exp, noise, variant = _experiment_number(key[0]), float(key[1]), str(key[2])
        for run_dir in runs_by_key[key]:
            path = Path(base) / run_dir if base is not None else Path(run_dir)
            try:
                reason = (unusable or {}).get(str(run_dir)) or run_failure(path)
            except OSError as exc:  # an unreadable run folder
                reason = f"unreadable: {exc.strerror or exc}"
            run = None
            if reason is None:
                try:
                    run = load_run(path)
                    run.run_dir = str(run_dir)
                except (RunLoadError, OSError) as exc:
                    reason = str(exc).replace(str(path), str(run_dir))
            if run is None:
                failed.append({"experiment": exp, "noise": noise, "variant": variant,
                               "run_dir": str(run_dir), "reason": reason})
                continue
            used += 1
            grouped.setdefault(exp, {}).setdefault(noise, {}).setdefault(variant, []).append(run)

    out: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "threshold": threshold,
        "baseline": BASELINE,
        "variant_order": list(VARIANT_ORDER),
        "variant_labels": dict(VARIANT_LABELS),
        "decision_points": list(DECISION_POINTS),
        "value_window": VALUE_WINDOW,
        "experiment2": None,
        "experiment3": None,
    }
    for exp in sorted(grouped):
        levels = sorted(grouped[exp])
        blocks = {noise_key(nz): _block(nz, grouped[exp][nz], threshold, n_resamples, seed) for nz in levels}
        if exp == 2:
            out["experiment2"] = blocks[noise_key(levels[0])]
            if len(levels) > 1:
                out["experiment2_extra_noise"] = {noise_key(nz): blocks[noise_key(nz)] for nz in levels[1:]}
        else:
            out[f"experiment{exp}"] = {"noise_levels": levels, "by_noise": blocks}
    out["failed"] = failed
    out["n_runs"] = {"used": used, "failed": len(failed)}
    return to_jsonable(out)


# --------------------------------------------------------------------------- reading a summary


def vae_health(summary: Mapping, noise: float) -> Mapping | None:
    """The health block of the VAE used at ``noise`` (``summary["vae"]``, keys ``noise_key`` or
    ``noise_0.05``-style), or None."""
    for k, h in ((summary.get("vae") if isinstance(summary, Mapping) else None) or {}).items():
        try:
            level = float(str(k).replace("noise_", ""))
        except ValueError:
            continue
        if abs(level - float(noise)) < 1e-9 and isinstance(h, Mapping):
            return h
    return None


def collapse_threshold(summary: Mapping) -> int:
    """Fewer active units than this and a VAE counts as collapsed: the rule its health records
    (``introspection.vae.COLLAPSED_BELOW``); 5 for summaries from before it was recorded."""
    for h in (summary.get("vae") or {}).values():
        if isinstance(h, Mapping) and isinstance(h.get("collapsed_below"), int):
            return h["collapsed_below"]
    return 5


def vae_collapsed(summary: Mapping, noise: float) -> bool:
    """Is the VAE at ``noise`` collapsed (``collapsed`` set, or fewer than 5 active units)?
    False when the summary holds no health for it."""
    h = vae_health(summary, noise)
    if h is None:
        return False
    au = h.get("active_units")
    return bool(h.get("collapsed")) or (isinstance(au, (int, float)) and au < collapse_threshold(summary))
