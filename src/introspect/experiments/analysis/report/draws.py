"""The report's table of feature-network draws: experiment 2 on each FE alone, beside the pooled result (a
sweep with ``fe_draws`` > 1)."""

from __future__ import annotations

from introspect.experiments.analysis.report.blocks import Block, Paragraph, Table, Written
from introspect.experiments.analysis.report.numbers import NONE, PercentCI, PointsCI, PValue
from introspect.experiments.analysis.report.reading import variant_label
from introspect.experiments.analysis.summary import BASELINE, CONTROL, NoiseBlock, SweepSummary


def _row(name: str, block: NoiseBlock) -> list[str | Written]:
    base = block.variants.get(BASELINE)
    best = block.best_variant_by_mean_success
    row: list[str | Written] = [name, str(base.n_seeds) if base else NONE,
                                f"{base.seed_outcomes.reached}/{base.seed_outcomes.n}" if base else NONE,
                                PercentCI(base.mean_success if base else None), variant_label(best) if best else NONE]
    if best is None or best == BASELINE:
        return row + [NONE] * 4
    over_b, over_c = block.differences_vs_bbrl.get(best), block.differences_vs_bbrl_scaled.get(best)
    welch_b, welch_c = block.welch_vs_bbrl.get(best), block.welch_vs_bbrl_scaled.get(best)
    return row + [PointsCI(over_b.mean_success_gain if over_b else None), PValue(welch_b.p if welch_b else None),
                  PointsCI(over_c.mean_success_gain if over_c and best != CONTROL else None),
                  PValue(welch_c.p if welch_c and best != CONTROL else None)]


def draws_items(summary: SweepSummary) -> list[Block]:
    """The paragraph and table of the draws, or nothing for a sweep of one FE."""
    draws = summary.experiment2_by_draw
    if not draws or summary.experiment2 is None:
        return []
    header = ["FE draw", "seeds", "bbrl seeds reaching 80 %", "bbrl mean success [CI]", "best variant",
              "its gain vs bbrl", "Welch p vs bbrl", "its gain vs control", "Welch p vs control"]
    rows = [_row(f"{d} (cloning seed {d})", block) for d, block in enumerate(draws)]
    rows.append(_row(f"all {len(draws)}, pooled", summary.experiment2))
    return [Paragraph(f"Feature-network draws: experiment 2 on each of the {len(draws)} FEs alone (draw d: "
                      "behaviours cloned with seed d, its own VAE and runs); the tables above pool every draw's "
                      "seeds. Gains in pp of mean success over training, 95 % bootstrap CIs."), Table(header, rows)]
