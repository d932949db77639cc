"""The aggregate metrics' figures of experiment 2 (no noise), from each group's records
(:class:`~introspect.experiments.analysis.summary_aggregates.GroupAggregates`): the performance profile of
final success, the IQM sample-efficiency curve and the fraction of seeds learned (Kaplan-Meier)."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from introspect.experiments.analysis.report.reading import in_report_order, variant_color, variant_label
from introspect.experiments.analysis.summary import SweepSummary
from introspect.experiments.analysis.summary_aggregates import BandCurve, GroupAggregates

PROFILE, IQM_CURVE, TIME_TO_LEARN = "agg_performance_profile", "agg_iqm_curve", "agg_time_to_learn"
CAPTIONS = {
    PROFILE: "Not in the paper — experiment 2: performance profile, the fraction of seeds whose final success "
             "exceeds τ, with 95 % bootstrap bands over seeds (Agarwal et al., 2021).",
    IQM_CURVE: "Not in the paper — experiment 2: sample efficiency, the interquartile mean (IQM) of the seeds' "
               "evaluation success at each evaluation, with 95 % bootstrap bands over seeds.",
    TIME_TO_LEARN: "Not in the paper — experiment 2: the fraction of seeds that have learned (first evaluation "
                   "at or above the threshold) by each episode, Kaplan-Meier, with its 95 % band (exact "
                   "Clopper-Pearson when no seed is censored before the last one learned, as when all train "
                   "equally long; Greenwood's otherwise); a seed that never learns is censored at its last "
                   "evaluation.",
}


def _arms(summary: SweepSummary) -> dict[str, tuple[GroupAggregates, int]]:
    """Experiment 2's groups that have aggregates: those and each group's last evaluation episode."""
    block = summary.experiment2
    if block is None:
        return {}
    return {v: (g.aggregates, g.last_eval_episode) for v, g in block.variants.items() if g.aggregates is not None}


def _nan(values: list[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _plot(ax: Axes, c: BandCurve, color: str, label: str, step: bool = False, x_scale: float = 1.0) -> None:
    x = x_scale * np.asarray(c.x, dtype=float)
    y, lo, hi = (100 * _nan(v) for v in (c.value, c.low, c.high))
    if step:
        ax.step(x, y, where="post", color=color, label=label, lw=1.6)
        ax.fill_between(x, lo, hi, step="post", color=color, alpha=0.12, lw=0)
    else:
        ax.plot(x, y, color=color, label=label, lw=1.6)
        ax.fill_between(x, lo, hi, color=color, alpha=0.12, lw=0)


def _figure(summary: SweepSummary, pick: str) -> Figure | None:
    arms = _arms(summary)
    if not arms:
        return None
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    for i, v in enumerate(in_report_order(arms)):
        a, last = arms[v]
        label = f"{variant_label(v)} (n={a.runs})"
        if pick == PROFILE:
            _plot(ax, a.profile_final, variant_color(v, i), label, step=True, x_scale=100)
        elif pick == IQM_CURVE:
            _plot(ax, a.iqm_curve, variant_color(v, i), label)
        else:
            c = a.time_to_learn.curve  # held flat to the end of training
            curve = BandCurve([*c.x, float(last)], *([*xs, xs[-1]] for xs in (c.value, c.low, c.high)))
            _plot(ax, curve, variant_color(v, i), label, step=True)
    if pick == PROFILE:
        ax.set(xlabel="τ: final success (%)", ylabel="seeds with final success > τ (%)", title="Performance profile")
    elif pick == IQM_CURVE:
        ax.axhline(100 * summary.threshold, color="k", ls="--", lw=0.8, alpha=0.6)
        ax.set(xlabel="training episodes", ylabel="IQM success (%)", title="Sample efficiency (IQM over seeds)")
    else:
        ax.set(xlabel="training episodes", ylabel="seeds learned (%)",
               title=f"Time to learn (first evaluation ≥ {100 * summary.threshold:g} %)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right" if pick != PROFILE else "lower left")
    fig.tight_layout()
    return fig


def profile_figure(summary: SweepSummary) -> Figure | None:
    return _figure(summary, PROFILE)


def iqm_curve_figure(summary: SweepSummary) -> Figure | None:
    return _figure(summary, IQM_CURVE)


def time_to_learn_figure(summary: SweepSummary) -> Figure | None:
    return _figure(summary, TIME_TO_LEARN)
