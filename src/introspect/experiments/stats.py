"""Statistics over finished choreographer runs (SPEC §7).

A run directory holds ``eval.csv`` (``episode,success``) and ``train.csv``
(``episode,reward,success,value_approach,value_grasp,value_retract,behaviours``).
:func:`summarize_sweep` turns a sweep's run directories into one
JSON-serialisable summary (NaN → ``None``) that :mod:`introspect.experiments.report`
renders, and :func:`compare_with_paper` sets our numbers beside the paper's.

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
  threshold count as missing; ``n_reached`` says how many did).
"""

from __future__ import annotations

import csv
import math
import re
import warnings
from dataclasses import dataclass, field
from functools import reduce
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from scipy import stats as sps

from introspect.choreographer import VARIANTS
from introspect.env import BEHAVIOURS

__all__ = [
    "BASELINE",
    "DECISION_POINTS",
    "PAPER_CLAIMS",
    "RunCurves",
    "RunLoadError",
    "VALUE_WINDOW",
    "VARIANT_LABELS",
    "VARIANT_ORDER",
    "bootstrap_ci",
    "bootstrap_diff_ci",
    "compare_with_paper",
    "episodes_to_reach",
    "load_run",
    "moving_average",
    "noise_key",
    "run_failure",
    "summarize_group",
    "summarize_sweep",
    "to_jsonable",
    "welch",
]

SCHEMA_VERSION = 1
BASELINE = "bbrl"
VARIANT_ORDER: tuple[str, ...] = VARIANTS  # the report's order
VARIANT_LABELS: dict[str, str] = {
    "bbrl": "BBRL (baseline)",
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
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            missing = [c for c in required if c not in header]
            if missing:
                raise RunLoadError(f"{path}: missing column(s) {', '.join(missing)}")
            return list(reader)
    except UnicodeDecodeError:
        raise RunLoadError(f"{path}: not a text CSV file") from None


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
    eval_path = run_dir / "eval.csv"
    if not eval_path.is_file():
        raise RunLoadError(f"{run_dir}: missing eval.csv")
    rows = _read_rows(eval_path, ("episode", "success"))
    if not rows:
        raise RunLoadError(f"{eval_path}: no evaluation rows")
    ep = np.array([int(_float(r["episode"], f"{eval_path} episode")) for r in rows], dtype=np.int64)
    su = np.array([_float(r["success"], f"{eval_path} success") for r in rows], dtype=float)
    if np.any(~np.isfinite(su)) or np.any((su < 0) | (su > 1)):
        raise RunLoadError(f"{eval_path}: success must be a fraction in [0, 1]")
    order = _dedupe_sorted(ep)
    run = RunCurves(str(run_dir), ep[order], su[order])

    train_path = run_dir / "train.csv"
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
    return run


def run_failure(run_dir: str | Path) -> str | None:
    """Why a run counts as failed (a ``FAILED`` file's message, or no ``eval.csv``), else None."""
    run_dir = Path(run_dir)
    failed = run_dir / "FAILED"
    if (run_dir / "result.json").exists():
        failed = run_dir / ".no-such-file"  # finished after an earlier failure: the finish counts
    elif (run_dir / "config.json").exists():  # a real run folder that has not finished
        if not failed.exists():
            return "incomplete (no result.json): still running or killed"
    if failed.exists():
        try:
            msg = failed.read_text(errors="replace").strip()
        except OSError:
            msg = ""
        return msg.splitlines()[0][:500] if msg else "FAILED (no message)"
    if not (run_dir / "eval.csv").is_file():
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
    subsampled to at most 500 points; ``episodes`` gives their x values).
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
    reached = np.array([e for e in per_seed_ep if e is not None], dtype=float)
    ep_lo, ep_hi = bootstrap_ci(reached, n_resamples=n_resamples, seed=seed)

    values = np.full((n, 3), np.nan)
    for i, r in enumerate(runs):
        for k in range(3):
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
        "threshold": threshold,
        "episodes_to_threshold": episodes_to_reach(common, mean, threshold),
        "episodes_to_threshold_seeds": {
            "per_seed": per_seed_ep,
            "n_reached": int(reached.size),
            "mean": float(reached.mean()) if reached.size else math.nan,
            "ci": [ep_lo, ep_hi],
            "note": "seeds that never reach the threshold count as missing",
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
    ranked = [v for v in variants if variants[v]["mean_success"]["mean"] is not None]
    best = max(ranked, key=lambda v: (variants[v]["mean_success"]["mean"], -_variant_sort_key(v)[0])) if ranked else None
    return to_jsonable({
        "noise": float(noise),
        "variants": variants,
        "welch_vs_bbrl": welch_res,
        "differences_vs_bbrl": diffs,
        "best_variant_by_mean_success": best,
    })


def summarize_sweep(
    runs_by_key: Mapping[tuple[Any, float, str], Sequence[str | Path]],
    threshold: float = 0.8,
    n_resamples: int = 10000,
    seed: int = 0,
    base: str | Path | None = None,
) -> dict[str, Any]:
    """Summary of a whole sweep, JSON-serialisable (NaN → None), deterministic.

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
                 best_variant_by_mean_success}
    """
    failed: list[dict[str, Any]] = []
    grouped: dict[int, dict[float, dict[str, list[RunCurves]]]] = {}
    keys = sorted(runs_by_key, key=lambda k: (_experiment_number(k[0]), float(k[1]), _variant_sort_key(str(k[2]))))
    used = 0
    for key in keys:
        exp, noise, variant = _experiment_number(key[0]), float(key[1]), str(key[2])
        for run_dir in runs_by_key[key]:
            path = Path(base) / run_dir if base is not None else Path(run_dir)
            reason = run_failure(path)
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


# --------------------------------------------------------------------------- paper claims


def _get(summary: Mapping, *path: Any) -> Any:
    cur: Any = summary
    for p in path:
        if not isinstance(cur, Mapping) or p not in cur:
            return None
        cur = cur[p]
    return cur


def _exp2_variant(summary: Mapping, variant: str) -> Mapping | None:
    return _get(summary, "experiment2", "variants", variant)


def _episodes_claim(key: str, variant: str, paper: float, lo: float, hi: float, text: str,
                    never_ok: bool = False) -> dict[str, Any]:
    rule = (f"agree if our mean curve first reaches the threshold at {lo:g}-{hi:g} episodes"
            + (" or never within ≥ %g trained episodes" % lo if never_ok else "")
            + "; cannot tell if the variant was not run" + ("" if never_ok else " or trained too briefly"))

    def extract(summary: Mapping) -> Any:
        g = _exp2_variant(summary, variant)
        return None if g is None else g.get("episodes_to_threshold")

    def judge(ours: Any, summary: Mapping) -> tuple[bool | None, str]:
        g = _exp2_variant(summary, variant)
        if g is None:
            return None, f"{variant} not run in experiment 2"
        last = g.get("last_eval_episode") or 0
        seeds = f"{g.get('n_seeds')} seed(s); per-seed reached {g['episodes_to_threshold_seeds']['n_reached']}"
        if ours is None:
            if last >= lo:
                if never_ok:
                    return True, f"never reached within {last} episodes, consistent with 'only after ~{paper:g}' ({seeds})"
                return False, f"never reached within {last} episodes ({seeds})"
            return None, f"never reached, but only {last} episodes were evaluated ({seeds})"
        if ours < lo:
            return False, f"faster than the paper ({seeds})"
        if ours > hi:
            return False, f"slower than the paper ({seeds})"
        return True, f"within {lo:g}-{hi:g} ({seeds})"

    return {"key": key, "text": text, "paper": paper, "unit": "episodes", "rule": rule,
            "extract": extract, "judge": judge}


def _best_claim() -> dict[str, Any]:
    def extract(summary: Mapping) -> Any:
        return _get(summary, "experiment2", "best_variant_by_mean_success")

    def judge(ours: Any, summary: Mapping) -> tuple[bool | None, str]:
        variants = _get(summary, "experiment2", "variants") or {}
        if "means_logvar" not in variants or len(variants) < 2:
            return None, "needs means_logvar and at least one other variant"
        ms = {v: g["mean_success"]["mean"] for v, g in variants.items()}
        detail = ", ".join(f"{v} {100 * m:.1f}%" for v, m in ms.items() if m is not None)
        return ours == "means_logvar", f"mean success over training: {detail}"

    return {"key": "means_logvar_best", "text": "2C (means + log-variance) is the best variant",
            "paper": "means_logvar", "unit": "variant",
            "rule": "agree if means_logvar has the highest mean success over training in experiment 2",
            "extract": extract, "judge": judge}


def _gain_claim() -> dict[str, Any]:
    paper, tol = 3.6, 3.0

    def best(summary: Mapping) -> tuple[str | None, Any]:
        diffs = _get(summary, "experiment2", "differences_vs_bbrl") or {}
        cands = [(v, d["mean_success_gain"]["diff"]) for v, d in diffs.items()
                 if d["mean_success_gain"]["diff"] is not None]
        if not cands:
            return None, None
        return max(cands, key=lambda c: c[1])

    def extract(summary: Mapping) -> Any:
        v, d = best(summary)
        return None if d is None else round(100.0 * d, 3)

    def judge(ours: Any, summary: Mapping) -> tuple[bool | None, str]:
        v, _ = best(summary)
        if ours is None:
            return None, "needs bbrl and at least one introspective variant"
        g = _get(summary, "experiment2", "differences_vs_bbrl", v)
        ci = g["mean_success_gain"]["ci"]
        fin = g["final_success_gain"]["diff"]
        ci_txt = "n/a" if None in ci else f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"
        fin_txt = "n/a" if fin is None else f"{100 * fin:+.1f} pp"
        return (ours > 0 and abs(ours - paper) <= tol,
                f"best variant {v}: {ours:+.1f} pp, 95% CI {ci_txt}; final-success gain {fin_txt}")

    return {"key": "introspection_success_gain", "text": "introspection adds ~3.6 % success",
            "paper": paper, "unit": "percentage points",
            "rule": f"agree if the best variant's gain in mean success over training vs bbrl is > 0 "
                    f"and within ±{tol:g} pp of {paper:g}",
            "extract": extract, "judge": judge}


def _value_claim(point: str, paper: float) -> dict[str, Any]:
    def extract(summary: Mapping) -> Any:
        return _get(summary, "experiment2", "differences_vs_bbrl", "means_logvar", "state_value_diff", point, "diff")

    def judge(ours: Any, summary: Mapping) -> tuple[bool | None, str]:
        if ours is None:
            return None, "needs bbrl and means_logvar runs that reached this decision point"
        ci = _get(summary, "experiment2", "differences_vs_bbrl", "means_logvar", "state_value_diff", point, "ci")
        ci_txt = "n/a" if not ci or None in ci else f"[{ci[0]:.2f}, {ci[1]:.2f}]"
        return (ours > 0 and abs(ours - paper) <= 0.5 * paper, f"95% CI {ci_txt}; the value scale depends on the reward scale")

    return {"key": f"means_logvar_value_gain_{point}",
            "text": f"2C raises the mean {point} state value by {paper:g}",
            "paper": paper, "unit": "value",
            "rule": f"agree if our 2C − bbrl difference of mean V({point}) is > 0 and within ±50 % of {paper:g}",
            "extract": extract, "judge": judge}


def _welch_claim(variant: str, label: str, paper: float) -> dict[str, Any]:
    def extract(summary: Mapping) -> Any:
        return _get(summary, "experiment2", "welch_vs_bbrl", variant, "p")

    def judge(ours: Any, summary: Mapping) -> tuple[bool | None, str]:
        w = _get(summary, "experiment2", "welch_vs_bbrl", variant)
        if w is None:
            return None, f"needs bbrl and {variant} runs"
        if ours is None:
            return None, f"needs ≥ 2 seeds each (have {w.get('n_a')} and {w.get('n_b')})"
        better = (w["mean_a"] or 0) > (w["mean_b"] or 0)
        direction = "higher" if better else "not higher"
        return (better and ours < 0.05,
                f"{variant} mean success {direction} than bbrl; t = {w['t']:.2f}, n = {w['n_a']} vs {w['n_b']}")

    return {"key": f"welch_{variant}", "text": f"Welch's test {label} vs BBRL: p = {paper:g}",
            "paper": paper, "unit": "p-value",
            "rule": "agree if our p < 0.05 and the variant's mean success is higher than bbrl's",
            "extract": extract, "judge": judge}


PAPER_CLAIMS: list[dict[str, Any]] = [
    _episodes_claim("bbrl_episodes_to_80", "bbrl", 2000, 1500, 2500,
                    "BBRL reaches 80 % success only after ~2000 episodes", never_ok=True),
    _episodes_claim("means_fe_episodes_to_80", "means_fe", 700, 400, 1000,
                    "2A (means + FE) reaches ~80 % at ~700 episodes"),
    _episodes_claim("means_episodes_to_80", "means", 700, 400, 1000,
                    "2B (means only) reaches ~80 % at ~700 episodes"),
    _episodes_claim("means_logvar_episodes_to_80", "means_logvar", 600, 300, 900,
                    "2C (means + log-variance) converges at ~600 episodes"),
    _best_claim(),
    _gain_claim(),
    _value_claim("approach", 1.02),
    _value_claim("grasp", 0.55),
    _value_claim("retract", 0.25),
    _welch_claim("means_fe", "2A", 0.0259),
    _welch_claim("means_logvar", "2C", 0.0119),
]
"""One entry per claim of SPEC §7: ``key``, ``text``, ``paper`` value, ``unit``,
``rule`` (plain-language agreement rule), ``extract(summary) -> ours`` and
``judge(ours, summary) -> (agree: bool | None, note)``."""


def compare_with_paper(summary: Mapping) -> list[dict[str, Any]]:
    """Our number beside each paper claim: ``[{key, claim, paper, ours, agree, note, rule, unit}]``;
    ``agree`` is None when we cannot tell (variant not run, too few seeds, too short)."""
    rows = []
    thr = summary.get("threshold", 0.8) if isinstance(summary, Mapping) else 0.8
    for c in PAPER_CLAIMS:
        try:
            ours = c["extract"](summary)
            agree, note = c["judge"](ours, summary)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            ours, agree, note = None, None, f"not computable from this summary ({type(exc).__name__})"
        if c["unit"] == "episodes" and thr != 0.8:
            note = f"{note}; threshold here is {thr:g}, not 0.8"
        rows.append(to_jsonable({"key": c["key"], "claim": c["text"], "paper": c["paper"], "ours": ours,
                                 "agree": None if agree is None else bool(agree), "note": note,
                                 "rule": c["rule"], "unit": c["unit"]}))
    return rows
