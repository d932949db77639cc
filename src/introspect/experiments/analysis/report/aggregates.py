"""The report's "aggregate metrics" sections: beside the paper's own statistics, what deep RL reports now
(Agarwal et al., 2021): the IQM and optimality gap of the seeds' success, the probability of improvement
over BBRL and over the scaling control, the median time to learn, and (experiment 2) three figures."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from introspect.experiments.analysis.report import aggregate_figures as agg
from introspect.experiments.analysis.report.blocks import Block, Cell, Figure, Paragraph, Section, Table, Written
from introspect.experiments.analysis.report.figures import caption
from introspect.experiments.analysis.report.numbers import NONE, Improvements, IntervalPercent, MedianTimeToLearn
from introspect.experiments.analysis.report.reading import in_report_order, noise_text, variant_label
from introspect.experiments.analysis.summary import BASELINE, CONTROL, NoiseBlock, SweepSummary

HEADER = ["variant", "IQM final success", "IQM mean success", "optimality gap (final)", "median time to learn",
          "P(> bbrl), final / mean", "P(> control), final / mean"]
INTRO = ("Beside the paper's statistics, the aggregates deep RL reports now (Agarwal et al., 2021; rliable's "
         "definitions, see Methods). IQM: the interquartile mean over seeds (the mean of the middle 50 %). "
         "Optimality gap: how far the seeds fall short of 100 % on average. Median time to learn: the "
         "Kaplan-Meier median of the episode at which a seed's own evaluation first reaches {threshold}, a seed "
         "that never does censored at its last evaluation. P(> bbrl): the chance that a seed of the variant "
         "beats a seed of BBRL (ties count half). 95 % bootstrap CIs over seeds in brackets.")


def _rows(block: NoiseBlock) -> list[list[str | Cell | Written]]:
    rows: list[list[str | Cell | Written]] = []
    vs_base, vs_ctl = block.improvement_vs_bbrl or {}, block.improvement_vs_bbrl_scaled or {}
    for v in in_report_order(block.variants):
        a = block.variants[v].aggregates
        if a is None:
            continue
        rows.append([variant_label(v), IntervalPercent(a.iqm_final), IntervalPercent(a.iqm_mean),
                     IntervalPercent(a.optimality_gap_final), MedianTimeToLearn(a.time_to_learn),
                     NONE if v == BASELINE else Improvements(vs_base.get(v)),
                     NONE if v in (BASELINE, CONTROL) else Improvements(vs_ctl.get(v))])
    return rows


def aggregate_sections(summary: SweepSummary, figures: Sequence[Path]) -> list[Section]:
    """Experiment 2's and experiment 3's aggregate-metrics sections (none for an experiment not run, or whose
    summary has no aggregates)."""
    secs: list[Section] = []
    intro = Paragraph(INTRO.format(threshold=f"{100 * summary.threshold:g} %"))
    exp2 = summary.experiment2
    if exp2 is not None and _rows(exp2):
        shown = {agg.PROFILE, agg.IQM_CURVE, agg.TIME_TO_LEARN}
        figs: list[Block] = [Figure(f, caption(f)) for f in figures if f.stem in shown]
        secs.append(Section("Experiment 2: aggregate metrics", [
            intro, Paragraph(f"Noise {noise_text(exp2.noise)}."), Table(list(HEADER), _rows(exp2)), *figs]))
    exp3 = summary.experiment3
    if exp3 is not None and any(_rows(b) for b in exp3.by_noise):
        rows = [[noise_text(b.noise), *row] for b in exp3.by_noise for row in _rows(b)]
        secs.append(Section("Experiment 3: aggregate metrics", [
            intro if not secs else Paragraph("As for experiment 2, at each noise level."),
            Table(["noise", *HEADER], rows)]))
    return secs
