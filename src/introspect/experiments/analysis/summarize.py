"""From run folders to a :class:`~.summary.SweepSummary` (protocol §7): each group of seeds, each
comparison with the baseline and the scaling control, what failed and why.

The numbers come from :mod:`.stats` on arrays; each group's per-seed samples stay arrays
(:class:`GroupSamples`) for its comparisons, so nothing is recomputed from the JSON-ready record.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import reduce
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from introspect.experiments.analysis.results import (
    DECISION_POINTS,
    RunCurves,
    RunLoadError,
    RunProblem,
    load_run,
    run_failure,
)
from introspect.experiments.analysis.stats import (
    LOCK_RULE,
    VALUE_WINDOW,
    _curve_ci,
    _finite,
    bootstrap_ci,
    bootstrap_diff_ci,
    dominant_sequence,
    episodes_to_reach,
    is_locked,
    moving_average,
    welch,
)
from introspect.experiments.analysis.summary import (
    BASELINE,
    CONTROL,
    SCHEMA_VERSION,
    VARIANT_LABELS,
    VARIANT_ORDER,
    BaselineComparison,
    Comparison,
    Difference,
    FailedRun,
    GroupSummary,
    NoiseBlock,
    NoiseExperiment,
    RunCounts,
    SeedOutcome,
    SeedOutcomes,
    SeedsToThreshold,
    StatBlock,
    SweepSummary,
    TrainCurves,
    ValueCurves,
    Welch,
)
from introspect.experiments.analysis.summary_aggregates import Improvement, group_aggregates, improvement
from introspect.experiments.layout import GroupKey
from introspect.records import to_jsonable

CURVE_DECIMALS = 6
MAX_CURVE_POINTS = 500  # value / train curves are subsampled to at most this many points


def _rounded(x: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(x, dtype=float), CURVE_DECIMALS)


def _json_list(x: Any) -> list[Any]:  # Any: JSON numbers, nulls or nested lists, as the array holds
    return to_jsonable(np.asarray(x))


def _stat_block(samples: np.ndarray, n_resamples: int, seed: int) -> StatBlock:
    """mean, sample std, bootstrap CI and the per-seed values (NaN seeds excluded from stats)."""
    raw = np.asarray(samples, dtype=float)
    x = raw[np.isfinite(raw)]
    lo, hi = bootstrap_ci(x, n_resamples=n_resamples, seed=seed)
    std = float(x.std(ddof=1)) if x.size > 1 else (0.0 if x.size else math.nan)
    mean = to_jsonable(float(x.mean()) if x.size else math.nan)
    return StatBlock(mean, to_jsonable(std), tuple(to_jsonable([lo, hi])),
                     int(x.size), to_jsonable(raw.tolist()))


def seed_outcome(run: RunCurves, episodes: ArrayLike, success: ArrayLike,
                 threshold: float = 0.8) -> SeedOutcome:
    """One seed's outcome: did its own evaluation curve (``success`` at ``episodes``) reach
    ``threshold``, and is it locked (:func:`~.stats.is_locked`)?"""
    e = episodes_to_reach(episodes, success, threshold)
    seq, share, k = dominant_sequence(run.train_behaviours)
    return SeedOutcome(e is not None, e, is_locked(run.train_behaviours, e is not None), seq, to_jsonable(share), k)


@dataclass(frozen=True)
class GroupSamples:
    """A group's per-seed samples as arrays (NaN: missing), what its comparisons are computed from."""

    mean_success: np.ndarray
    final_success: np.ndarray
    state_values: np.ndarray  # seeds x decision points


def _training_curves(runs: list[RunCurves], window: int) -> tuple[ValueCurves, TrainCurves, int]:
    n_train = min(r.train_episodes.size for r in runs)
    eps: list[int] = []
    values: dict[str, list[float | None]] = {d: [] for d in DECISION_POINTS}
    reward: list[float | None] = []
    success: list[float | None] = []
    if n_train > 0:
        # every `stride`-th episode of the (already smoothed) curves, always keeping the last one
        stride = max(1, math.ceil(n_train / MAX_CURVE_POINTS))
        keep = np.unique(np.append(np.arange(0, n_train, stride), n_train - 1))

        def avg(rows: list[np.ndarray]) -> list[float | None]:
            m = np.stack([moving_average(x[:n_train], window) for x in rows])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                return _json_list(_rounded(np.nanmean(m, axis=0))[keep])

        eps = _json_list(runs[0].train_episodes[:n_train][keep])
        for k, d in enumerate(DECISION_POINTS):
            values[d] = avg([r.train_values[:, k] for r in runs])
        reward = avg([r.train_reward for r in runs])
        success = avg([r.train_success for r in runs])
    return (ValueCurves(window, eps, **values), TrainCurves(window, list(eps), reward, success), int(n_train))


def summarize_group(runs: list[RunCurves], threshold: float = 0.8, n_resamples: int = 10000, seed: int = 0,
                    window: int = VALUE_WINDOW) -> tuple[GroupSummary, GroupSamples]:
    """One variant's seeds: its summary, and the per-seed samples its comparisons use."""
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
    ep_ci = bootstrap_ci(reached, n_resamples=n_resamples, seed=seed)
    values = np.full((n, len(DECISION_POINTS)), np.nan)
    for i, r in enumerate(runs):
        for k in range(len(DECISION_POINTS)):
            col = r.train_values[:, k] if r.train_values.size else np.zeros(0)
            col = col[np.isfinite(col)]
            if col.size:
                values[i, k] = col.mean()
    value_curves, train_curves, n_train = _training_curves(runs, window)
    samples = GroupSamples(mat.mean(axis=1), mat[:, -1], values)
    group = GroupSummary(
        n_seeds=n, run_dirs=[r.run_dir for r in runs], eval_episodes=_json_list(common),
        success_mean=_json_list(_rounded(mean)), success_std=_json_list(_rounded(std)),
        success_ci_low=_json_list(_rounded(lo)), success_ci_high=_json_list(_rounded(hi)),
        success_per_seed=_json_list(_rounded(mat)), threshold=threshold,
        episodes_to_threshold=episodes_to_reach(common, mean, threshold),
        episodes_to_threshold_seeds=SeedsToThreshold(
            per_seed_ep, int(reached.size), to_jsonable(float(reached.mean()) if reached.size else math.nan),
            tuple(to_jsonable(list(ep_ci))), "seeds that never reach the threshold count as missing"),
        seed_outcomes=SeedOutcomes(n, sum(o.reached for o in outcomes), sum(o.locked is True for o in outcomes),
                                   sum(o.locked is None for o in outcomes), LOCK_RULE, outcomes),
        final_success=_stat_block(samples.final_success, n_resamples, seed),
        mean_success=_stat_block(samples.mean_success, n_resamples, seed),
        state_values={d: _stat_block(values[:, k], n_resamples, seed) for k, d in enumerate(DECISION_POINTS)},
        value_curves=value_curves, train_curves=train_curves, n_train_episodes=n_train,
        last_eval_episode=int(common[-1]))
    return group, samples


# ----------------------------------------------------------------------------- comparisons, blocks, the sweep
def _variant_sort_key(v: str) -> tuple[int, str]:
    return (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else len(VARIANT_ORDER), v)


def _difference(a: np.ndarray, b: np.ndarray, n_resamples: int, seed: int) -> Difference:
    x, y = _finite(a), _finite(b)
    d = float(x.mean() - y.mean()) if x.size and y.size else math.nan
    return Difference(to_jsonable(d), tuple(to_jsonable(list(bootstrap_diff_ci(x, y, n_resamples=n_resamples,
                                                                                seed=seed)))))


def _welch(a: np.ndarray, b: np.ndarray) -> Welch:
    return Welch(**to_jsonable(welch(a, b)))


def _comparison(g: GroupSamples, ref: GroupSamples, n_resamples: int, seed: int) -> Comparison:
    return Comparison(_difference(g.mean_success, ref.mean_success, n_resamples, seed),
                      _difference(g.final_success, ref.final_success, n_resamples, seed))


def _block(noise: float, groups: dict[str, list[RunCurves]], threshold: float, n_resamples: int,
           seed: int) -> NoiseBlock:
    summarized = {v: summarize_group(groups[v], threshold, n_resamples, seed)
                  for v in sorted(groups, key=_variant_sort_key)}
    variants = {v: g for v, (g, _) in summarized.items()}
    samples = {v: s for v, (_, s) in summarized.items()}
    welch_base: dict[str, Welch] = {}
    diffs_base: dict[str, BaselineComparison] = {}
    if BASELINE in variants:
        base, base_s = variants[BASELINE], samples[BASELINE]
        for v in variants:
            if v == BASELINE:
                continue
            welch_base[v] = _welch(samples[v].mean_success, base_s.mean_success)
            e_v, e_b = variants[v].episodes_to_threshold, base.episodes_to_threshold
            c = _comparison(samples[v], base_s, n_resamples, seed)
            diffs_base[v] = BaselineComparison(
                c.mean_success_gain, c.final_success_gain,
                {d: _difference(samples[v].state_values[:, k], base_s.state_values[:, k], n_resamples, seed)
                 for k, d in enumerate(DECISION_POINTS)},
                (e_v - e_b) if (e_v is not None and e_b is not None) else None)
    welch_ctl: dict[str, Welch] = {}
    diffs_ctl: dict[str, Comparison] = {}
    if CONTROL in variants:  # our scaling control: does a variant's gain survive well-scaled inputs?
        for v in variants:
            if v in (BASELINE, CONTROL):
                continue
            welch_ctl[v] = _welch(samples[v].mean_success, samples[CONTROL].mean_success)
            diffs_ctl[v] = _comparison(samples[v], samples[CONTROL], n_resamples, seed)
    ranked = [v for v in variants if variants[v].mean_success.mean is not None]
    best = max(ranked, key=lambda v: (variants[v].mean_success.mean, -_variant_sort_key(v)[0])) if ranked else None
    return NoiseBlock(float(noise), variants, welch_base, diffs_base, welch_ctl, diffs_ctl, best)


def summarize_sweep(
    runs_by_group: Mapping[GroupKey, Sequence[str | Path]],
    threshold: float = 0.8,
    n_resamples: int = 10000,
    seed: int = 0,
    base: str | Path | None = None,
    unusable: Mapping[str, str] | None = None,
) -> SweepSummary:
    """The summary of a sweep's runs, deterministic: ``runs_by_group`` maps each :class:`~.layout.GroupKey`
    ``(experiment, noise, variant)`` (experiment 2 or 3) to run directories.

    With ``base``, run directories are relative to it and recorded as given, so the summary does
    not depend on where the sweep folder lives. Failed runs (a ``FAILED`` file, no ``eval.csv``, an
    unreadable or incomplete run, or one ``unusable`` names with why it is not the run asked for
    there) are listed under ``failed`` and never used."""
    failed: list[FailedRun] = []
    grouped: dict[int, dict[float, dict[str, list[RunCurves]]]] = {}
    for exp, noise, variant in sorted(runs_by_group, key=lambda k: (int(k[0]), float(k[1]), _variant_sort_key(k[2]))):
        exp, noise = int(exp), float(noise)
        if exp not in (2, 3):
            raise ValueError(f"experiment {exp}: the summary holds experiments 2 and 3")
        for run_dir in runs_by_group[GroupKey(exp, noise, variant)]:
            path = Path(base) / run_dir if base is not None else Path(run_dir)
            try:
                why = (unusable or {}).get(str(run_dir))
                problem = RunProblem(why) if why else run_failure(path)
            except OSError as exc:  # an unreadable run folder
                problem = RunProblem(f"unreadable: {exc.strerror or exc}")
            run = None
            if problem is None:
                try:
                    run = load_run(path)
                    run.run_dir = str(run_dir)
                except (RunLoadError, OSError) as exc:
                    problem = RunProblem(str(exc).replace(str(path), str(run_dir)), getattr(exc, "incomplete", False))
            if run is None:
                assert problem is not None  # a run is left unloaded only for a problem found
                failed.append(FailedRun(exp, noise, variant, str(run_dir), problem.reason, problem.incomplete))
                continue
            grouped.setdefault(exp, {}).setdefault(noise, {}).setdefault(variant, []).append(run)
    blocks = {exp: [_block(nz, grouped[exp][nz], threshold, n_resamples, seed) for nz in sorted(grouped[exp])]
              for exp in grouped}
    exp2, exp3, extra = None, None, None
    if 2 in blocks:
        exp2, *rest = blocks[2]
        extra = rest or None
    if 3 in blocks:
        exp3 = NoiseExperiment(sorted(grouped[3]), blocks[3])
    used = sum(len(runs) for levels in grouped.values() for vs in levels.values() for runs in vs.values())
    return with_aggregates(SweepSummary(schema_version=SCHEMA_VERSION, threshold=threshold, baseline=BASELINE,
                        variant_order=list(VARIANT_ORDER), variant_labels=dict(VARIANT_LABELS),
                        decision_points=list(DECISION_POINTS), value_window=VALUE_WINDOW, experiment2=exp2,
                        experiment3=exp3, failed=failed, n_runs=RunCounts(used, len(failed)),
                        experiment2_extra_noise=extra), n_resamples, seed)


# ----------------------------------------------------------------------------- aggregate metrics
def _nan(values: Sequence[float | None]) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in values], dtype=float)


def _group_with_aggregates(g: GroupSummary, n_resamples: int, seed: int) -> GroupSummary:
    if g.aggregates is not None:
        return g
    curves = np.array([_nan(row) for row in g.success_per_seed], dtype=float).reshape(g.n_seeds, -1)
    return replace(g, aggregates=group_aggregates(
        _nan(g.final_success.per_seed), _nan(g.mean_success.per_seed), g.eval_episodes, curves,
        g.episodes_to_threshold_seeds.per_seed, g.threshold, seed, n_resamples))


def _block_with_aggregates(b: NoiseBlock, n_resamples: int, seed: int) -> NoiseBlock:
    groups = {v: _group_with_aggregates(g, n_resamples, seed) for v, g in b.variants.items()}

    def against(ref: str, skip: tuple[str, ...]) -> dict[str, Improvement] | None:
        if ref not in groups:
            return None
        r = groups[ref]
        return {v: improvement(_nan(g.final_success.per_seed), _nan(g.mean_success.per_seed),
                               _nan(r.final_success.per_seed), _nan(r.mean_success.per_seed), seed, n_resamples)
                for v, g in groups.items() if v not in skip}

    return replace(b, variants=groups,
                   improvement_vs_bbrl=b.improvement_vs_bbrl or against(BASELINE, (BASELINE,)),
                   improvement_vs_bbrl_scaled=b.improvement_vs_bbrl_scaled or against(CONTROL, (BASELINE, CONTROL)))


def with_aggregates(summary: SweepSummary, n_resamples: int = 10000, seed: int = 0) -> SweepSummary:
    """``summary`` with every group's aggregate metrics and every comparison's P(improvement), made from its
    own per-seed numbers where it lacks them (a summary of schema 1 or 2)."""

    def blocks(bs: Sequence[NoiseBlock] | None) -> list[NoiseBlock] | None:
        return None if bs is None else [_block_with_aggregates(b, n_resamples, seed) for b in bs]

    exp2, exp3 = summary.experiment2, summary.experiment3
    return replace(
        summary, experiment2=None if exp2 is None else _block_with_aggregates(exp2, n_resamples, seed),
        experiment3=None if exp3 is None else replace(exp3, by_noise=blocks(exp3.by_noise) or []),
        experiment2_extra_noise=blocks(summary.experiment2_extra_noise),
        experiment2_by_draw=blocks(summary.experiment2_by_draw))


def summarize_experiment2(runs_by_group: Mapping[GroupKey, Sequence[str | Path]], n_resamples: int = 10000,
                          base: str | Path | None = None,
                          unusable: Mapping[str, str] | None = None) -> NoiseBlock | None:
    """Experiment 2 alone (its noise-free block) of ``runs_by_group`` (as :func:`summarize_sweep` reads it); None
    when none of its runs is usable."""
    runs = {group: folders for group, folders in runs_by_group.items() if group.exp == 2}
    return summarize_sweep(runs, n_resamples=n_resamples, base=base, unusable=unusable).experiment2


def summarize_draws(runs_by_draw: Sequence[Mapping[GroupKey, Sequence[str | Path]]], base: str | Path | None = None,
                    unusable: Mapping[str, str] | None = None) -> list[NoiseBlock] | None:
    """Experiment 2 of each feature-network draw alone, by draw: None for a sweep of one draw (the pooled block is
    that draw's), or while a draw has no usable run."""
    if len(runs_by_draw) < 2:
        return None
    blocks = []
    for runs in runs_by_draw:
        block = summarize_experiment2(runs, base=base, unusable=unusable)
        if block is None:
            return None
        blocks.append(block)
    return blocks
