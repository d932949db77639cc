"""Our values of the paper's claims: each function reads one kind of :class:`~.rules.Measurement` from a
:class:`~.summary.SweepSummary`, or raises :class:`Undecided` saying what the summary lacks. The claims
table (:data:`.claims.CLAIMS`) pairs each with the rule that checks it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from introspect.choreographer import INTERNAL_STATE_VARIANTS, PAPER_VARIANTS
from introspect.experiments.analysis.rules import (
    BaselineLearning,
    CurveShare,
    EpisodesPair,
    EpisodesTo,
    Measurement,
    Need,
    Ranking,
    Verdict,
    WelchReading,
)
from introspect.experiments.analysis.stats import EPS
from introspect.experiments.analysis.summary import BASELINE, GroupSummary, NoiseBlock, SweepSummary

__all__ = ["Undecided", "bbrl_learns", "best_introspection_gain", "best_paper_variant", "block_at",
           "episodes_to_80", "episodes_vs_bbrl", "final_gain", "group_at", "share_of_points_above_bbrl",
           "value_gain", "welch_p"]


class Undecided(Exception):
    """Our value cannot be computed from this summary: the message says why, ``need`` what it lacks."""

    def __init__(self, message: str, need: Need = Need.RUN, at_least: int | None = None) -> None:
        super().__init__(message)
        self.verdict = Verdict(None, message, need, at_least)



# --------------------------------------------------------------------------- reading the summary


def block_at(summary: SweepSummary, exp: int, noise: float) -> NoiseBlock:
    """Experiment ``exp``'s block at ``noise`` (experiment 2: noise 0); Undecided if it was not run."""
    if exp == 2:
        blk = summary.experiment2
    else:
        blk = summary.experiment3.at(noise) if summary.experiment3 else None
    if blk is None:
        raise Undecided(f"experiment {exp}" + (f" at noise {noise:g}" if exp != 2 else "") + " not run")
    return blk


def group_at(summary: SweepSummary, variant: str, exp: int = 2, noise: float = 0.0) -> GroupSummary:
    """A variant's seeds in that block; Undecided if it was not run there."""
    g = block_at(summary, exp, noise).variants.get(variant)
    if g is None:
        raise Undecided(f"{variant} not run in experiment {exp}" + (f" at noise {noise:g}" if exp != 2 else ""))
    return g


def _seeds(g: GroupSummary) -> str:
    return f"{g.n_seeds} seed(s), {g.episodes_to_threshold_seeds.n_reached} reached 80 % alone"


def _ci_pp(ci: Any) -> str:
    return "n/a" if not ci or None in ci else f"[{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]"


def _ep(e: int | None, g: GroupSummary) -> str:
    return str(e) if e is not None else f"never (≤ {g.last_eval_episode})"


# --------------------------------------------------------------------------- our values


def episodes_to_80(variant: str) -> Callable[[SweepSummary], EpisodesTo]:
    """Experiment 2: first episode at which the variant's mean success curve reaches 80 %."""
    def ours(s: SweepSummary) -> EpisodesTo:
        g = group_at(s, variant)
        return EpisodesTo(g.episodes_to_threshold, note=_seeds(g), last=g.last_eval_episode or 0)
    return ours


def bbrl_learns(s: SweepSummary) -> BaselineLearning:
    """Experiment 2: BBRL's locked seeds and mean final success (does the baseline learn at all?)."""
    g = group_at(s, BASELINE)
    locked, n, final = g.seed_outcomes.locked, g.n_seeds, g.final_success.mean
    if not n or final is None:
        raise Undecided("bbrl's seed outcomes or final success were not recorded", Need.SEEDS, 1)
    return BaselineLearning(f"{locked}/{n} locked, final {100 * final:.0f} %", note=_seeds(g), locked=locked, n=n,
                            final=final, undecided=g.seed_outcomes.undecided, last=g.last_eval_episode or 0)


def best_paper_variant(s: SweepSummary) -> Ranking:
    """Experiment 2: the paper's variant (BBRL, 2A-2D; not our control) with the highest mean success (None
    when two or more share it)."""
    exp2 = s.experiment2
    variants = {v: g for v, g in (exp2.variants if exp2 else {}).items() if v in PAPER_VARIANTS}
    if "means_logvar" not in variants or len(variants) < 2:
        raise Undecided("needs means_logvar and at least one other variant")
    ms = {v: g.mean_success.mean for v, g in variants.items() if g.mean_success.mean is not None}
    if not ms:
        raise Undecided("no mean success")
    high = max(ms.values())
    top = tuple(v for v, m in ms.items() if m >= high - EPS)
    learned = sum(variants[v].episodes_to_threshold_seeds.n_reached > 0 for v in ms)
    return Ranking(top[0] if len(top) == 1 else None, None if len(top) == 1 else "tie: " + " = ".join(top),
                   note="mean success over training: " + ", ".join(f"{v} {100 * m:.1f}%" for v, m in ms.items()),
                   means=ms, top=top, learned=learned)


def best_introspection_gain(s: SweepSummary) -> Measurement:
    """Experiment 2: the largest gain in mean success over training of an internal-state variant vs bbrl (pp)."""
    exp2 = s.experiment2
    diffs = exp2.differences_vs_bbrl if exp2 else {}
    cands = {v: d.mean_success_gain.diff for v, d in diffs.items()
             if v in INTERNAL_STATE_VARIANTS and d.mean_success_gain.diff is not None}
    if not cands:
        raise Undecided("needs bbrl and at least one internal-state variant")
    v = max(cands, key=lambda v: cands[v])
    fin = diffs[v].final_success_gain.diff
    return Measurement(round(100 * cands[v], 3),
                       note=f"best variant {v}: 95% CI {_ci_pp(diffs[v].mean_success_gain.ci)}; final-success "
                            f"gain {'n/a' if fin is None else f'{100 * fin:+.1f} pp'}")


def value_gain(point: str, variant: str = "means_logvar") -> Callable[[SweepSummary], Measurement]:
    """Experiment 2: the variant's mean critic value at ``point`` minus bbrl's (means over training)."""
    def ours(s: SweepSummary) -> Measurement:
        exp2 = s.experiment2
        comp = exp2.differences_vs_bbrl.get(variant) if exp2 else None
        d = comp.state_value_diff.get(point) if comp else None
        if d is None or d.diff is None:
            raise Undecided(f"needs bbrl and {variant} runs that reached this decision point")
        ci = d.ci
        return Measurement(d.diff, note=f"95% CI {'n/a' if not ci or None in ci else f'[{ci[0]:.2f}, {ci[1]:.2f}]'}"
                                        "; the value scale depends on the reward scale")
    return ours


def welch_p(variant: str) -> Callable[[SweepSummary], WelchReading]:
    """Experiment 2: Welch's t-test p of the variant's per-seed mean success vs bbrl's."""
    def ours(s: SweepSummary) -> WelchReading:
        exp2 = s.experiment2
        w = exp2.welch_vs_bbrl.get(variant) if exp2 else None
        if w is None:
            raise Undecided(f"needs bbrl and {variant} runs")
        if w.p is None or w.t is None:
            raise Undecided(f"needs ≥ 2 seeds each (have {w.n_a} and {w.n_b})", Need.SEEDS, 2)
        higher = (w.mean_a or 0) > (w.mean_b or 0)
        better = (exp2.improvement_vs_bbrl or {}).get(variant) if exp2 else None
        beside = ""  # the probability of improvement on the same samples, beside the test (not part of the rule)
        if better is not None and better.mean.value is not None:
            lo, hi = better.mean.ci
            ci = "" if lo is None or hi is None else f" [{lo:.2f}, {hi:.2f}]"
            beside = f"; P({variant} > bbrl) = {better.mean.value:.2f}{ci}"
        return WelchReading(w.p, higher=higher,
                            note=f"{variant} mean success {'higher' if higher else 'not higher'} than bbrl; "
                                 f"t = {w.t:.2f}, n = {w.n_a} vs {w.n_b}{beside}")
    return ours


def episodes_vs_bbrl(variant: str, noise: float, exp: int = 3) -> Callable[[SweepSummary], EpisodesPair]:
    """Episodes to 80 % (mean curves) of the variant and of bbrl at the same noise level."""
    def ours(s: SweepSummary) -> EpisodesPair:
        g, b = group_at(s, variant, exp, noise), group_at(s, BASELINE, exp, noise)
        ev, eb = g.episodes_to_threshold, b.episodes_to_threshold
        return EpisodesPair(f"{_ep(ev, g)} vs {_ep(eb, b)}", note=f"{variant}: {_seeds(g)}; bbrl: {_seeds(b)}",
                            variant=ev, bbrl=eb)
    return ours


def share_of_points_above_bbrl(variant: str, noise: float, exp: int = 3) -> Callable[[SweepSummary], CurveShare]:
    """% of the common evaluation points at which the variant's mean success curve is ≥ bbrl's."""
    def ours(s: SweepSummary) -> CurveShare:
        g, b = group_at(s, variant, exp, noise), group_at(s, BASELINE, exp, noise)
        gv = {e: m for e, m in zip(g.eval_episodes, g.success_mean) if m is not None}
        bv = {e: m for e, m in zip(b.eval_episodes, b.success_mean) if m is not None}
        common = [e for e in sorted(gv) if e in bv]
        if not common:
            raise Undecided("no common evaluation episode")
        share = sum(gv[e] >= bv[e] - EPS for e in common) / len(common)
        diff = sum(gv[e] - bv[e] for e in common) / len(common)
        return CurveShare(round(100 * share, 1), f"{100 * share:.0f} % of points",
                          f"{len(common)} evaluation points; mean curve {100 * diff:+.1f} pp vs bbrl on average",
                          share=share, mean_diff=diff)
    return ours


def final_gain(variant: str, noise: float, exp: int = 3) -> Callable[[SweepSummary], Measurement]:
    """Final success of the variant minus bbrl's (means over seeds, pp)."""
    def ours(s: SweepSummary) -> Measurement:
        group_at(s, variant, exp, noise)  # raise Undecided if either was not run
        group_at(s, BASELINE, exp, noise)
        comp = block_at(s, exp, noise).differences_vs_bbrl.get(variant)
        d = comp.final_success_gain if comp else None
        if d is None or d.diff is None:
            raise Undecided("no final success")
        return Measurement(round(100 * d.diff, 3), f"{100 * d.diff:+.1f} pp", f"95% CI {_ci_pp(d.ci)} pp")
    return ours
