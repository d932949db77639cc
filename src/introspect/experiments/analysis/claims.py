"""The paper's claims as data: what the report compares with the paper, and by what rule.

:data:`CLAIMS` (at the bottom) is the whole comparison, one row per claim: the claim in words, the paper's
value, the unit, how our value is read from the sweep summary (``ours``: a :class:`~.summary.SweepSummary`
to the :class:`~.rules.Measurement` its rule checks) and the agreement rule (``rule``: its text is built
from the parameters its check uses, so the two cannot drift apart). :func:`evaluate_claims` evaluates every
row to a :class:`ClaimRow` whose ``agree`` is True / False / None (cannot tell: what it needs is
:mod:`.scale`'s). :func:`control_gains` is our scaling control (not a claim of the paper): how much of each
internal-state variant's gain over ``bbrl`` remains over ``bbrl_scaled``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from introspect.choreographer import INTERNAL_STATE_VARIANTS, PAPER_NAMES, PAPER_VARIANTS
from introspect.experiments.analysis.rules import (
    _EPS,
    BaselineLearning,
    CurveShare,
    EpisodesPair,
    EpisodesTo,
    Measurement,
    Need,
    Rule,
    Verdict,
    WelchReading,
    at_most,
    converges_faster,
    equals,
    greater_than,
    higher_at_share,
    learns,
    positive_within,
    positive_within_share,
    significant_and_higher,
    within,
)
from introspect.experiments.analysis.scale import preset_that_tells, scale_of, told_by_text
from introspect.experiments.analysis.summary import (
    BASELINE,
    CONTROL,
    GroupSummary,
    NoiseBlock,
    SweepSummary,
    vae_collapsed,
)
from introspect.records import JSONRecord, to_jsonable

__all__ = ["CLAIMS", "Claim", "ClaimRow", "ControlGain", "Measurement", "Rule", "Undecided", "control_gains",
           "evaluate_claims"]

EXP3_VARIANTS = ("means_fe", "means", "means_logvar")  # the paper omits 2D under noise
EXP3_LEVELS = (0.05, 0.10)


class Undecided(Exception):
    """Our value cannot be computed from this summary: the message says why, ``need`` what it lacks."""

    def __init__(self, message: str, need: Need = Need.RUN, at_least: int | None = None) -> None:
        super().__init__(message)
        self.verdict = Verdict(None, message, need, at_least)


@dataclass(frozen=True)
class Claim:
    key: str
    text: str  # the paper's claim, in words
    paper: Any  # the paper's value
    unit: str
    ours: Callable[[SweepSummary], Measurement]  # raises Undecided; the measurement is of the kind ``rule`` checks
    rule: Rule
    experiment: int = 2
    noise: float = 0.0
    variants: tuple[str, ...] = ()  # what the verdict depends on (marks claims read off a collapsed VAE)
    vs_bbrl: bool = False  # a comparison with BBRL: not judged when BBRL did not learn at that level


@dataclass(frozen=True)
class ClaimRow(JSONRecord):
    """A claim evaluated on a summary: ``agree`` None when we cannot tell, and then ``need`` what this
    scale lacks and ``told_by`` the smallest preset that runs what it needs (None: none does);
    ``ours_text`` (or None) how the report prints ``ours``; ``vae_collapsed``: the verdict reads a variant
    whose VAE (at that noise) has collapsed."""

    key: str
    claim: str
    paper: Any
    ours: Any
    ours_text: str | None
    agree: bool | None
    note: str
    rule: str
    unit: str
    experiment: int
    noise: float
    vae_collapsed: bool
    need: Need | None = None
    told_by: str | None = None


@dataclass(frozen=True)
class ControlGain(JSONRecord):
    """An internal-state variant's gain in mean success over training vs bbrl and vs the control (pp), and
    the share of the first that remains (None unless the gain over bbrl is positive)."""

    variant: str
    gain_vs_bbrl_pp: float | None
    gain_vs_control_pp: float
    gain_vs_control_ci_pp: tuple[float | None, ...]
    remaining: float | None
    welch_p_vs_control: float | None
    vae_collapsed: bool


# --------------------------------------------------------------------------- reading the summary


def _block(summary: SweepSummary, exp: int, noise: float) -> NoiseBlock:
    if exp == 2:
        blk = summary.experiment2
    else:
        blk = summary.experiment3.at(noise) if summary.experiment3 else None
    if blk is None:
        raise Undecided(f"experiment {exp}" + (f" at noise {noise:g}" if exp != 2 else "") + " not run")
    return blk


def _group(summary: SweepSummary, variant: str, exp: int = 2, noise: float = 0.0) -> GroupSummary:
    g = _block(summary, exp, noise).variants.get(variant)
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
        g = _group(s, variant)
        return EpisodesTo(g.episodes_to_threshold, note=_seeds(g), last=g.last_eval_episode or 0)
    return ours


def bbrl_learns(s: SweepSummary) -> BaselineLearning:
    """Experiment 2: BBRL's locked seeds and mean final success (does the baseline learn at all?)."""
    g = _group(s, BASELINE)
    locked, n, final = g.seed_outcomes.locked, g.n_seeds, g.final_success.mean
    if not n or final is None:
        raise Undecided("bbrl's seed outcomes or final success were not recorded", Need.SEEDS, 1)
    return BaselineLearning(f"{locked}/{n} locked, final {100 * final:.0f} %", note=_seeds(g), locked=locked, n=n,
                            final=final)


def best_paper_variant(s: SweepSummary) -> Measurement:
    """Experiment 2: the paper's variant (BBRL, 2A-2D; not our control) with the highest mean success."""
    exp2 = s.experiment2
    variants = {v: g for v, g in (exp2.variants if exp2 else {}).items() if v in PAPER_VARIANTS}
    if "means_logvar" not in variants or len(variants) < 2:
        raise Undecided("needs means_logvar and at least one other variant")
    ms = {v: g.mean_success.mean for v, g in variants.items() if g.mean_success.mean is not None}
    if not ms:
        raise Undecided("no mean success")
    return Measurement(max(ms, key=lambda v: ms[v]),
                       note="mean success over training: " + ", ".join(f"{v} {100 * m:.1f}%" for v, m in ms.items()))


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
        if w.p is None:
            raise Undecided(f"needs ≥ 2 seeds each (have {w.n_a} and {w.n_b})", Need.SEEDS, 2)
        higher = (w.mean_a or 0) > (w.mean_b or 0)
        return WelchReading(w.p, higher=higher,
                            note=f"{variant} mean success {'higher' if higher else 'not higher'} than bbrl; "
                                 f"t = {w.t:.2f}, n = {w.n_a} vs {w.n_b}")
    return ours


def episodes_vs_bbrl(variant: str, noise: float, exp: int = 3) -> Callable[[SweepSummary], EpisodesPair]:
    """Episodes to 80 % (mean curves) of the variant and of bbrl at the same noise level."""
    def ours(s: SweepSummary) -> EpisodesPair:
        g, b = _group(s, variant, exp, noise), _group(s, BASELINE, exp, noise)
        ev, eb = g.episodes_to_threshold, b.episodes_to_threshold
        return EpisodesPair(f"{_ep(ev, g)} vs {_ep(eb, b)}", note=f"{variant}: {_seeds(g)}; bbrl: {_seeds(b)}",
                            variant=ev, bbrl=eb)
    return ours


def share_of_points_above_bbrl(variant: str, noise: float, exp: int = 3) -> Callable[[SweepSummary], CurveShare]:
    """% of the common evaluation points at which the variant's mean success curve is ≥ bbrl's."""
    def ours(s: SweepSummary) -> CurveShare:
        g, b = _group(s, variant, exp, noise), _group(s, BASELINE, exp, noise)
        gv = {e: m for e, m in zip(g.eval_episodes, g.success_mean) if m is not None}
        bv = {e: m for e, m in zip(b.eval_episodes, b.success_mean) if m is not None}
        common = [e for e in sorted(gv) if e in bv]
        if not common:
            raise Undecided("no common evaluation episode")
        share = sum(gv[e] >= bv[e] - _EPS for e in common) / len(common)
        diff = sum(gv[e] - bv[e] for e in common) / len(common)
        return CurveShare(round(100 * share, 1), f"{100 * share:.0f} % of points",
                          f"{len(common)} evaluation points; mean curve {100 * diff:+.1f} pp vs bbrl on average",
                          share=share, mean_diff=diff)
    return ours


def final_gain(variant: str, noise: float, exp: int = 3) -> Callable[[SweepSummary], Measurement]:
    """Final success of the variant minus bbrl's (means over seeds, pp)."""
    def ours(s: SweepSummary) -> Measurement:
        _group(s, variant, exp, noise)  # raise Undecided if either was not run
        _group(s, BASELINE, exp, noise)
        comp = _block(s, exp, noise).differences_vs_bbrl.get(variant)
        d = comp.final_success_gain if comp else None
        if d is None or d.diff is None:
            raise Undecided("no final success")
        return Measurement(round(100 * d.diff, 3), f"{100 * d.diff:+.1f} pp", f"95% CI {_ci_pp(d.ci)} pp")
    return ours


# --------------------------------------------------------------------------- the table


def _exp3_rows(noise: float) -> list[Claim]:
    at, k = f"at {100 * noise:g} % noise", f"{noise:g}"  # k: the level in the rows' keys, "0.05"
    rows = []
    for v in EXP3_VARIANTS:
        n = PAPER_NAMES[v]
        rows += [
            Claim(f"exp3_{k}_{v}_faster", f"{at}, {n} converges faster than BBRL", "faster",
                  "episodes to 80 %: variant vs bbrl", episodes_vs_bbrl(v, noise), converges_faster(),
                  3, noise, (v, BASELINE), True),
            Claim(f"exp3_{k}_{v}_higher_throughout", f"{at}, {n} has higher success than BBRL throughout training",
                  "higher throughout", "% of eval points ≥ bbrl", share_of_points_above_bbrl(v, noise),
                  higher_at_share(), 3, noise, (v, BASELINE), True),
            Claim(f"exp3_{k}_{v}_final", f"{at}, {n} " + ("does not end higher than BBRL (the paper's exception)"
                                                          if v == "means_logvar" else "ends higher than BBRL"),
                  "not higher" if v == "means_logvar" else "higher", "pp final success vs bbrl",
                  final_gain(v, noise), at_most(0) if v == "means_logvar" else greater_than(0), 3, noise,
                  (v, BASELINE), True),
        ]
    return rows


CLAIMS: tuple[Claim, ...] = (
    # key, the paper's claim, paper value, unit, our value, agreement rule, [experiment, noise, depends on]
    Claim("bbrl_learns", "BBRL learns the task (Fig. orig: its success climbs over 2000 episodes)", "learns",
          "locked seeds, final success", bbrl_learns, learns(), variants=("bbrl",)),
    Claim("bbrl_episodes_to_80", "BBRL reaches 80 % success only after ~2000 episodes", 2000, "episodes",
          episodes_to_80("bbrl"), within(1500, 2500, undecided_below=2500), variants=("bbrl",)),
    Claim("means_fe_episodes_to_80", "2A (means + FE) reaches ~80 % at ~700 episodes", 700, "episodes",
          episodes_to_80("means_fe"), within(400, 1000), variants=("means_fe",)),
    Claim("means_episodes_to_80", "2B (means only) reaches ~80 % at ~700 episodes", 700, "episodes",
          episodes_to_80("means"), within(400, 1000), variants=("means",)),
    Claim("means_logvar_episodes_to_80", "2C (means + log-variance) converges at ~600 episodes", 600, "episodes",
          episodes_to_80("means_logvar"), within(300, 900), variants=("means_logvar",)),
    Claim("means_logvar_best", "2C (means + log-variance) is the best variant (of BBRL, 2A-2D)", "means_logvar",
          "variant", best_paper_variant, equals("means_logvar"), variants=PAPER_VARIANTS),
    Claim("introspection_success_gain", "introspection adds ~3.6 % success (best variant's mean success - BBRL's)",
          3.6, "percentage points", best_introspection_gain, positive_within(3.6, 3.0),
          variants=PAPER_VARIANTS, vs_bbrl=True),
    Claim("means_logvar_value_gain_approach", "2C raises the mean approach state value by 1.02", 1.02, "value",
          value_gain("approach"), positive_within_share(1.02, 0.5), variants=("means_logvar", "bbrl"),
          vs_bbrl=True),
    Claim("means_logvar_value_gain_grasp", "2C raises the mean grasp state value by 0.55", 0.55, "value",
          value_gain("grasp"), positive_within_share(0.55, 0.5), variants=("means_logvar", "bbrl"),
          vs_bbrl=True),
    Claim("means_logvar_value_gain_retract", "2C raises the mean retract state value by 0.25", 0.25, "value",
          value_gain("retract"), positive_within_share(0.25, 0.5), variants=("means_logvar", "bbrl"),
          vs_bbrl=True),
    Claim("welch_means_fe", "Welch's test 2A vs BBRL: p = 0.0259", 0.0259, "p-value",
          welch_p("means_fe"), significant_and_higher(0.05), variants=("means_fe", "bbrl"), vs_bbrl=True),
    Claim("welch_means_logvar", "Welch's test 2C vs BBRL: p = 0.0119", 0.0119, "p-value",
          welch_p("means_logvar"), significant_and_higher(0.05), variants=("means_logvar", "bbrl"),
          vs_bbrl=True),
    # experiment 3 (section "Experiment 3"), per noise level and variant: faster, higher throughout, final
    *(c for noise in EXP3_LEVELS for c in _exp3_rows(noise)),
)


def evaluate_claims(summary: SweepSummary) -> list[ClaimRow]:
    """Every row of :data:`CLAIMS` evaluated on ``summary``, in order."""
    thr = summary.threshold
    rows = []
    for c in CLAIMS:
        m: Measurement | None = None
        try:
            m = c.ours(summary)
            verdict = c.rule.check(m)
        except Undecided as exc:
            verdict = exc.verdict
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            verdict = Verdict(None, f"not computable from this summary ({type(exc).__name__})")
        if verdict.agree is not None and c.vs_bbrl:
            why = _baseline_did_not_learn(summary, c.experiment, c.noise)
            if why is not None:  # a comparison with a baseline that does not learn proves nothing
                verdict = Verdict(None, why, Need.BASELINE)
        note = "; ".join(x for x in (verdict.why, m.note if m else "") if x)
        told_by = None
        if verdict.agree is None:
            try:
                scale = scale_of(_block(summary, c.experiment, c.noise))
            except Undecided:
                scale = (0, 0)
            told_by = preset_that_tells(c.experiment, c.noise, c.variants, verdict, *scale)
            needs = verdict.need.value if verdict.need else "a summary it can read"
            note = f"cannot tell at this scale: needs {needs} ({told_by_text(told_by, verdict)}); {note}"
        if c.rule.reads_threshold and thr != 0.8:
            note = f"{note}; threshold here is {thr:g}, not 0.8"
        collapsed = any(v != BASELINE and vae_collapsed(summary, c.noise) for v in c.variants)
        rows.append(ClaimRow(c.key, c.text, to_jsonable(c.paper), to_jsonable(m.value if m else None),
                             m.text if m else None, None if verdict.agree is None else bool(verdict.agree), note,
                             c.rule.text, c.unit, c.experiment, c.noise, collapsed, verdict.need, told_by))
    return rows


def _baseline_did_not_learn(summary: SweepSummary, exp: int, noise: float) -> str | None:
    """Why bbrl at this level is no baseline to compare with (most of its seeds locked, or none of them ever
    reached 80 %), or None if it learned."""
    try:
        g = _group(summary, BASELINE, exp, noise)
    except Undecided:
        return None
    locked, n = g.seed_outcomes.locked, g.n_seeds
    if n and locked > n / 2:
        return f"bbrl is locked in {locked} of {n} seeds"
    if g.episodes_to_threshold_seeds.n_reached == 0 and n:
        return f"bbrl never learned here (0 of {n} seeds reached 80 %)"
    return None


def control_gains(summary: SweepSummary) -> list[ControlGain]:
    """Our scaling control (experiment 2): for each internal-state variant, its gain over ``bbrl`` and over
    ``bbrl_scaled``. Empty when the control was not run."""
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
            v, None if gb is None else 100 * gb, 100 * gc,
            tuple(None if x is None else 100 * x for x in (vs_c.ci or (None, None))),
            gc / gb if gb is not None and gb > _EPS else None, welch_c.p if welch_c else None,
            vae_collapsed(summary, blk.noise)))
    return rows
