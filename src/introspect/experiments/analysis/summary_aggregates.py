"""A group of seeds' aggregate metrics as summary records: :mod:`.aggregate`'s numbers (IQM, optimality gap,
P(improvement), performance profile, IQM curve, time to learn), JSON-ready.

They are made from a group's per-seed numbers alone (each seed's final and mean success, its evaluation
curve, its first evaluation at the threshold), which every ``summary.json`` holds, so a summary written
before these records existed gets them from its own numbers (:func:`~.summarize.with_aggregates`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from introspect.experiments.analysis.aggregate import (
    RESAMPLES,
    Band,
    Estimate,
    aggregates,
    iqm_curve,
    performance_profile,
    probability_of_improvement,
    time_to_learn,
)
from introspect.records import JSONRecord, to_jsonable

PROFILE_TAUS = 21  # the performance profile's points in [0, 1] (every 5 pp: success is out of 20 episodes)
DECIMALS = 6


@dataclass(frozen=True)
class Interval(JSONRecord):
    """A point estimate and its 95 % bootstrap interval (None: no finite sample)."""

    value: float | None
    ci: tuple[float | None, ...]


@dataclass(frozen=True)
class BandCurve(JSONRecord):
    """A curve over ``x`` with its pointwise 95 % band."""

    x: list[float]
    value: list[float | None]
    low: list[float | None]
    high: list[float | None]


@dataclass(frozen=True)
class TimeToLearnRecord(JSONRecord):
    """The Kaplan-Meier fraction of seeds learned by episode x (a seed learns at its first evaluation at or
    above ``threshold``; one that never does is censored at its last evaluation), its Greenwood band, and the
    median time to learn with its interval (None: not reached)."""

    threshold: float
    runs: int
    learned: int
    curve: BandCurve
    median: float | None
    median_ci: tuple[float | None, ...]


@dataclass(frozen=True)
class GroupAggregates(JSONRecord):
    """rliable's aggregates of one group's seeds: of final success and of mean success over training, the
    IQM curve over the evaluations, the performance profile of final success, and the time to learn."""

    runs: int
    iqm_final: Interval
    iqm_mean: Interval
    median_final: Interval
    mean_final: Interval
    optimality_gap_final: Interval
    iqm_curve: BandCurve
    profile_final: BandCurve
    time_to_learn: TimeToLearnRecord


@dataclass(frozen=True)
class Improvement(JSONRecord):
    """P(X > Y): the chance that a seed of one group beats a seed of the other (ties count half), on final
    success and on mean success over training, with 95 % bootstrap intervals."""

    final: Interval
    mean: Interval


def _num(x: float) -> float | None:
    return to_jsonable(round(float(x), DECIMALS))


def _interval(e: Estimate) -> Interval:
    return Interval(_num(e.value), tuple(_num(c) for c in e.ci))


def _band(b: Band) -> BandCurve:
    return BandCurve([float(v) for v in b.x], *([_num(v) for v in arr] for arr in (b.y, b.low, b.high)))


def group_aggregates(final: ArrayLike, mean: ArrayLike, episodes: Sequence[int], curves: ArrayLike,
                     first: Sequence[int | None], threshold: float, seed: int = 0,
                     n_resamples: int = RESAMPLES) -> GroupAggregates:
    """The aggregates of one group: each seed's ``final`` and ``mean`` success, its evaluation curve (a row of
    ``curves`` at ``episodes``) and ``first``, its first evaluation episode at ``threshold`` (None: never,
    censored at the last evaluation)."""
    fin = aggregates(final, seed, n_resamples)
    mean_iqm = aggregates(mean, seed, n_resamples).iqm
    t = time_to_learn(first, [int(episodes[-1])] * len(first))
    ttl = TimeToLearnRecord(float(threshold), t.runs, t.learned,
                            _band(Band(t.x, t.fraction, t.low, t.high)), t.median, tuple(t.median_ci))
    taus = np.linspace(0.0, 1.0, PROFILE_TAUS)
    return GroupAggregates(fin.runs, _interval(fin.iqm), _interval(mean_iqm), _interval(fin.median),
                           _interval(fin.mean), _interval(fin.optimality_gap),
                           _band(iqm_curve(episodes, curves, seed, n_resamples)),
                           _band(performance_profile(final, taus, seed, n_resamples)), ttl)


def improvement(final_x: ArrayLike, mean_x: ArrayLike, final_y: ArrayLike, mean_y: ArrayLike, seed: int = 0,
                n_resamples: int = RESAMPLES) -> Improvement:
    """P(X > Y) of group X's seeds over group Y's, on final and on mean success."""
    return Improvement(_interval(probability_of_improvement(final_x, final_y, seed, n_resamples)),
                       _interval(probability_of_improvement(mean_x, mean_y, seed, n_resamples)))
