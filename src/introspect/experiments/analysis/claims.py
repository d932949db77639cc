"""The paper's claims as data: what the report compares with the paper, and by what rule.

:data:`CLAIMS` (at the bottom) is the whole comparison, one row per claim: the claim in words, the paper's
value, the unit, how our value is read from the sweep summary (``ours``: one of :mod:`.readings`, a
:class:`~.summary.SweepSummary` to the :class:`~.rules.Measurement` its rule checks) and the agreement rule
(``rule``: its text is built from the parameters its check uses, so the two cannot drift apart).
:func:`evaluate_claims` evaluates every row to a :class:`ClaimRow` whose ``agree`` is True / False / None
(cannot tell: what it needs is :mod:`.scale`'s). :func:`control_gains` is our scaling control (not a claim
of the paper): how much of each internal-state variant's gain over ``bbrl`` remains over ``bbrl_scaled``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from introspect.choreographer import INTERNAL_STATE_VARIANTS, PAPER_NAMES, PAPER_VARIANTS
from introspect.experiments.analysis.judgement import ClaimRow, ControlGain, Judgement
from introspect.experiments.analysis.readings import (
    Undecided,
    bbrl_learns,
    best_introspection_gain,
    best_paper_variant,
    block_at,
    episodes_to_80,
    episodes_vs_bbrl,
    final_gain,
    group_at,
    share_of_points_above_bbrl,
    value_gain,
    welch_p,
)
from introspect.experiments.analysis.rules import (
    Measurement,
    Need,
    Rule,
    Verdict,
    at_most,
    converges_faster,
    greater_than,
    higher_at_share,
    is_best,
    learns,
    positive_within,
    positive_within_share,
    significant_and_higher,
    within,
)
from introspect.experiments.analysis.scale import preset_that_tells, scale_of, told_by_text
from introspect.experiments.analysis.stats import EPS
from introspect.experiments.analysis.summary import BASELINE, CONTROL, SweepSummary
from introspect.protocol import EXP3_NOISE
from introspect.records import to_jsonable

__all__ = ["CLAIMS", "Claim", "ClaimRow", "ControlGain", "Judgement", "control_gains", "evaluate_claims", "judge"]

EXP3_VARIANTS = ("means_fe", "means", "means_logvar")  # the paper omits 2D under noise


@dataclass(frozen=True, kw_only=True)
class Claim:
    """One row of the comparison: the paper's claim, how our value is read, and the rule that judges it."""

    key: str
    text: str  # the paper's claim, in words
    paper: Any  # the paper's value
    unit: str
    ours: Callable[[SweepSummary], Measurement]  # raises Undecided; a measurement of the kind ``rule`` checks
    rule: Rule[Any]  # Any: the kind of measurement ``ours`` reads, which differs claim by claim
    experiment: int = 2
    noise: float = 0.0
    variants: tuple[str, ...] = ()  # what the verdict depends on (marks claims read off a collapsed VAE)
    vs_bbrl: bool = False  # a comparison with BBRL: not judged when BBRL did not learn at that level


# --------------------------------------------------------------------------- the table


def _vs_bbrl_at(noise: float, v: str, key: str, text: str, paper: str, unit: str,
                ours: Callable[[SweepSummary], Measurement], rule: Rule[Any]) -> Claim:
    """An experiment-3 row: variant ``v`` against bbrl at one noise level."""
    return Claim(key=f"exp3_{noise:g}_{v}_{key}", text=f"at {100 * noise:g} % noise, {PAPER_NAMES[v]} {text}",
                 paper=paper, unit=unit, ours=ours, rule=rule, experiment=3, noise=noise, variants=(v, BASELINE),
                 vs_bbrl=True)


def _exp3_rows(noise: float) -> list[Claim]:
    rows = []
    for v in EXP3_VARIANTS:
        exception = v == "means_logvar"  # the paper's exception: 2C does not end higher than BBRL
        rows += [
            _vs_bbrl_at(noise, v, "faster", "converges faster than BBRL", "faster",
                        "episodes to 80 %: variant vs bbrl", episodes_vs_bbrl(v, noise), converges_faster()),
            _vs_bbrl_at(noise, v, "higher_throughout", "has higher success than BBRL throughout training",
                        "higher throughout", "% of eval points ≥ bbrl", share_of_points_above_bbrl(v, noise),
                        higher_at_share()),
            _vs_bbrl_at(noise, v, "final", "does not end higher than BBRL (the paper's exception)" if exception
                        else "ends higher than BBRL", "not higher" if exception else "higher",
                        "pp final success vs bbrl", final_gain(v, noise),
                        at_most(0) if exception else greater_than(0)),
        ]
    return rows


CLAIMS: tuple[Claim, ...] = (
    Claim(key="bbrl_learns", text="BBRL learns the task (Fig. orig: its success climbs over 2000 episodes)",
          paper="learns", unit="locked seeds, final success", ours=bbrl_learns, rule=learns(),
          variants=("bbrl",)),
    Claim(key="bbrl_episodes_to_80", text="BBRL reaches 80 % success only after ~2000 episodes", paper=2000,
          unit="episodes", ours=episodes_to_80("bbrl"), rule=within(1500, 2500, undecided_below=2500),
          variants=("bbrl",)),
    Claim(key="means_fe_episodes_to_80", text="2A (means + FE) reaches ~80 % at ~700 episodes", paper=700,
          unit="episodes", ours=episodes_to_80("means_fe"), rule=within(400, 1000), variants=("means_fe",)),
    Claim(key="means_episodes_to_80", text="2B (means only) reaches ~80 % at ~700 episodes", paper=700,
          unit="episodes", ours=episodes_to_80("means"), rule=within(400, 1000), variants=("means",)),
    Claim(key="means_logvar_episodes_to_80", text="2C (means + log-variance) converges at ~600 episodes",
          paper=600, unit="episodes", ours=episodes_to_80("means_logvar"), rule=within(300, 900),
          variants=("means_logvar",)),
    Claim(key="means_logvar_best", text="2C (means + log-variance) is the best variant (of BBRL, 2A-2D)",
          paper="means_logvar", unit="variant", ours=best_paper_variant, rule=is_best("means_logvar"),
          variants=PAPER_VARIANTS),
    Claim(key="introspection_success_gain",
          text="introspection adds ~3.6 % success (best variant's mean success - BBRL's)", paper=3.6,
          unit="percentage points", ours=best_introspection_gain, rule=positive_within(3.6, 3.0),
          variants=PAPER_VARIANTS, vs_bbrl=True),
    *(Claim(key=f"means_logvar_value_gain_{point}", text=f"2C raises the mean {point} state value by {gain:g}",
            paper=gain, unit="value", ours=value_gain(point), rule=positive_within_share(gain, 0.5),
            variants=("means_logvar", "bbrl"), vs_bbrl=True)
      for point, gain in (("approach", 1.02), ("grasp", 0.55), ("retract", 0.25))),
    *(Claim(key=f"welch_{v}", text=f"Welch's test {PAPER_NAMES[v]} vs BBRL: p = {p:g}", paper=p, unit="p-value",
            ours=welch_p(v), rule=significant_and_higher(0.05), variants=(v, "bbrl"), vs_bbrl=True)
      for v, p in (("means_fe", 0.0259), ("means_logvar", 0.0119))),
    # experiment 3 (section "Experiment 3"), per noise level and variant: faster, higher throughout, final
    *(c for noise in EXP3_NOISE for c in _exp3_rows(noise)),
)


def judge(summary: SweepSummary) -> Judgement:
    """The summary judged once: what the report says of it beyond its numbers."""
    blocks = (summary.experiment2, *(summary.experiment3.by_noise if summary.experiment3 else ()))
    levels = {*(vae.noise for vae in summary.vae or []), *(c.noise for c in CLAIMS),
              *(blk.noise for blk in blocks if blk is not None)}
    collapsed = {noise: summary.vae_collapsed(noise) for noise in levels}
    gains = _control_gains(summary, collapsed)
    return Judgement(claims=_claim_rows(summary, collapsed), control_gains=gains, collapsed=collapsed,
                     collapsed_levels=tuple(vae.noise for vae in summary.vae or [] if collapsed[vae.noise]),
                     collapse_below=summary.collapse_threshold,
                     worse_than_mean_levels=tuple(vae.noise for vae in summary.vae or []
                                                  if summary.vae_worse_than_mean(vae.noise)),
                     unreadable_health=tuple((vae.noise, vae.problem) for vae in summary.vae or [] if vae.problem))


def evaluate_claims(summary: SweepSummary) -> list[ClaimRow]:
    """Every row of :data:`CLAIMS` evaluated on ``summary``, in order."""
    return judge(summary).claims


def control_gains(summary: SweepSummary) -> list[ControlGain]:
    """Our scaling control (experiment 2): for each internal-state variant, its gain over ``bbrl`` and over
    ``bbrl_scaled``. Empty when the control was not run."""
    return judge(summary).control_gains


def _claim_rows(summary: SweepSummary, collapsed: Mapping[float, bool]) -> list[ClaimRow]:
    thr = summary.threshold
    rows = []
    for c in CLAIMS:
        m: Measurement | None = None
        try:
            m = c.ours(summary)
            verdict = c.rule.check(m)
        except Undecided as exc:  # each reading says what the summary lacks; any other error is a bug
            verdict = exc.verdict
        if verdict.agree is not None and c.vs_bbrl:
            why = _baseline_did_not_learn(summary, c.experiment, c.noise)
            if why is not None:  # a comparison with a baseline that does not learn proves nothing
                verdict = Verdict(None, why, Need.BASELINE)
        note = "; ".join(x for x in (verdict.why, m.note if m else "") if x)
        told_by = None
        if verdict.agree is None:
            try:
                scale = scale_of(block_at(summary, c.experiment, c.noise))
            except Undecided:
                scale = (0, 0)
            told_by = preset_that_tells(c.experiment, c.noise, c.variants, verdict, *scale)
            needs = (verdict.need or Need.RUN).value
            note = f"cannot tell at this scale: needs {needs} ({told_by_text(told_by, verdict)}); {note}"
        if c.rule.reads_threshold and thr != 0.8:
            note = f"{note}; threshold here is {thr:g}, not 0.8"
        reads_vae = any(v != BASELINE for v in c.variants)
        reads_collapsed = collapsed[c.noise] and reads_vae
        if reads_vae and summary.vae_problem_at(c.noise):
            note = f"{note}; the VAE's health here is unreadable, so whether it collapsed is unknown".lstrip("; ")
        rows.append(ClaimRow(key=c.key, claim=c.text, paper=to_jsonable(c.paper),
                             ours=to_jsonable(m.value if m else None), ours_text=m.text if m else None,
                             agree=None if verdict.agree is None else bool(verdict.agree), note=note,
                             rule=c.rule.text, unit=c.unit, experiment=c.experiment, noise=c.noise,
                             vae_collapsed=reads_collapsed, need=verdict.need, told_by=told_by))
    return rows


def _baseline_did_not_learn(summary: SweepSummary, exp: int, noise: float) -> str | None:
    """Why bbrl at this level is no baseline to compare with (most of its seeds locked, or none of them ever
    reached 80 %), or None if it learned."""
    try:
        g = group_at(summary, BASELINE, exp, noise)
    except Undecided:
        return None
    locked, n = g.seed_outcomes.locked, g.n_seeds
    if n and locked > n / 2:
        return f"bbrl is locked in {locked} of {n} seeds"
    if g.episodes_to_threshold_seeds.n_reached == 0 and n:
        return f"bbrl never learned here (0 of {n} seeds reached 80 %)"
    return None


def _control_gains(summary: SweepSummary, collapsed: Mapping[float, bool]) -> list[ControlGain]:
    blk = summary.experiment2
    if blk is None or CONTROL not in blk.variants:
        return []
    rows = []
    for v in INTERNAL_STATE_VARIANTS:
        vs_b = blk.differences_vs_bbrl[v].mean_success_gain if v in blk.differences_vs_bbrl else None
        vs_c = blk.differences_vs_bbrl_scaled[v].mean_success_gain if v in blk.differences_vs_bbrl_scaled else None
        if vs_c is None or vs_c.diff is None:
            continue
        gb, gc = (vs_b.diff if vs_b else None), vs_c.diff
        welch_c = blk.welch_vs_bbrl_scaled.get(v)
        rows.append(ControlGain(
            variant=v, gain_vs_bbrl_pp=None if gb is None else 100 * gb, gain_vs_control_pp=100 * gc,
            gain_vs_control_ci_pp=tuple(None if x is None else 100 * x for x in (vs_c.ci or (None, None))),
            remaining=gc / gb if gb is not None and gb > EPS else None,
            welch_p_vs_control=welch_c.p if welch_c else None, vae_collapsed=collapsed[blk.noise]))
    return rows
