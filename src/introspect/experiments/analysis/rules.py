"""The agreement rules of the claims table (:mod:`.claims`): each rule's text is built from the same
parameters its check uses, so what the report says and what it checks cannot drift apart. A rule checks a
:class:`Measurement` (our value read from the summary), of the kind the rule needs."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any, Generic, TypeVar

from introspect.experiments.analysis.stats import EPS, LOCK_TAIL_MIN
from introspect.protocol import TRAINING_EPISODES

HIGHER_SHARE = 0.90  # "higher throughout training": at >= 90 % of the evaluation points
# "BBRL learns" (Fig. orig): at most this many locked seeds (of 10; scaled to the seeds run) and this mean final
# success. A comparison with a baseline most of whose seeds are locked is not judged ("cannot tell").
BBRL_MAX_LOCKED, BBRL_LOCKED_OF, BBRL_MIN_FINAL = 2, 10, 0.60
# The paper's BBRL climbs over its 2000 training episodes: a lower final success after fewer is no disagreement.
BBRL_MIN_EPISODES = TRAINING_EPISODES


# --------------------------------------------------------------------------- what the rules check


@dataclass(frozen=True)
class Measurement:
    """Our value of a claim: ``value`` (the table's "ours"), ``text`` how the report prints it (None: the
    value as is), ``note`` what it was read from."""

    value: Any
    text: str | None = None
    note: str = ""


@dataclass(frozen=True, kw_only=True)
class EpisodesTo(Measurement):
    """Episodes to 80 % on a mean curve (``value`` None: never), and the last episode evaluated."""

    last: int


@dataclass(frozen=True, kw_only=True)
class BaselineLearning(Measurement):
    """BBRL's locked seeds of ``n`` (``undecided``: those too short for the lock rule), its mean final
    success, and the last episode evaluated."""

    locked: int
    n: int
    final: float
    undecided: int = 0
    last: int = 0


@dataclass(frozen=True, kw_only=True)
class Ranking(Measurement):
    """The variants' mean success over training (``value``: the best, None when the highest is shared), the
    variants sharing the highest, and how many variants had a seed reach 80 % on its own curve."""

    means: dict[str, float]
    top: tuple[str, ...]
    learned: int


@dataclass(frozen=True, kw_only=True)
class WelchReading(Measurement):
    """Welch's p (``value``), and whether the variant's mean is the higher."""

    higher: bool


@dataclass(frozen=True, kw_only=True)
class EpisodesPair(Measurement):
    """Episodes to 80 % of the variant's and of bbrl's mean curves (None: never)."""

    variant: int | None
    bbrl: int | None


@dataclass(frozen=True, kw_only=True)
class CurveShare(Measurement):
    """The share of the common evaluation points at which the variant's mean curve is ≥ bbrl's, and the
    mean difference of the curves over them."""

    share: float
    mean_diff: float


class Need(str, Enum):
    """What a claim that cannot be told at this scale lacks."""

    EPISODES = "more training episodes"
    SEEDS = "more seeds"
    BASELINE = "a baseline that learns"
    RUN = "runs this sweep did not make"


@dataclass(frozen=True)
class Verdict:
    """A rule's verdict: ``agree`` (None: cannot tell), why, and, when it cannot tell, what it would need
    (``at_least``: the episodes or seeds, when the rule knows how many)."""

    agree: bool | None
    why: str = ""
    need: Need | None = None
    at_least: int | None = None


M = TypeVar("M", bound=Measurement)


@dataclass(frozen=True)
class Rule(Generic[M]):
    text: str  # the rule in words, shown in the report
    check: Callable[[M], Verdict]
    reads_threshold: bool = False  # it reads episodes to the success threshold (80 % in the paper)


# --------------------------------------------------------------------------- the rules


def within(lo: float, hi: float, undecided_below: float | None = None) -> Rule[EpisodesTo]:
    """``undecided_below``: a curve that never reached 80 % is "cannot tell" unless evaluated for at least this
    many episodes (default ``hi``: before it, the curve may still reach 80 % within the range), and
    "disagree" after."""
    short = hi if undecided_below is None else undecided_below

    def check(m: EpisodesTo) -> Verdict:
        if m.value is None:
            if m.last < short:
                return Verdict(None, f"never reached, but only {m.last} episodes were evaluated", Need.EPISODES,
                               int(short))
            return Verdict(False, f"never reached within {m.last} episodes")
        return Verdict(lo <= m.value <= hi,
                       "faster than the paper" if m.value < lo else "slower than the paper" if m.value > hi else "")
    return Rule(f"agree if our mean curve first reaches 80 % at {lo:g}-{hi:g} episodes; cannot tell if not run "
                f"or never reached within < {short:g} evaluated episodes; disagree otherwise", check,
                reads_threshold=True)


def learns(max_locked: int = BBRL_MAX_LOCKED, of: int = BBRL_LOCKED_OF, min_final: float = BBRL_MIN_FINAL,
           min_episodes: int = BBRL_MIN_EPISODES) -> Rule[BaselineLearning]:
    """Seeds the lock rule cannot tell (fewer than its tail of training episodes) count as possibly locked;
    a final success below ``min_final`` is a disagreement only after ``min_episodes`` evaluated episodes."""
    def check(m: BaselineLearning) -> Verdict:
        allowed = max_locked * m.n / of
        why = f"at most {allowed:g} locked seeds allowed for {m.n}"
        if m.locked > allowed + EPS:
            return Verdict(False, why)
        short, at_least = [], 0  # why it cannot tell yet, and the episodes that would tell it
        if m.locked + m.undecided > allowed + EPS:
            short.append(f"{m.undecided} seed(s) too short for the lock rule (< {LOCK_TAIL_MIN} training episodes)")
            at_least = LOCK_TAIL_MIN
        if m.final < min_final - EPS and m.last < min_episodes:
            short.append(f"final success {100 * m.final:.0f} % after only {m.last} evaluated episodes")
            at_least = max(at_least, min_episodes)
        if short:
            return Verdict(None, "; ".join([why, *short]), Need.EPISODES, at_least)
        return Verdict(m.final >= min_final - EPS, why)
    return Rule(f"agree if at most {max_locked} of {of} seeds are locked (scaled to the seeds run) and the mean "
                f"final success is ≥ {100 * min_final:g} %; cannot tell if seeds too short for the lock rule "
                f"could be locked, or the final success is lower after < {min_episodes} evaluated episodes", check)


def equals(expected: Any) -> Rule[Measurement]:
    return Rule(f"agree if ours is {expected}", lambda m: Verdict(m.value == expected))


def is_best(expected: str) -> Rule[Ranking]:
    """A winner only if there is one: no variant that learned, or a shared highest mean, is "cannot tell"."""
    def check(m: Ranking) -> Verdict:
        if not m.learned:
            return Verdict(None, "no variant learned: no seed of any reached 80 %", Need.EPISODES)
        if len(m.top) > 1:
            return Verdict(None, f"a tie: {', '.join(m.top)} share the highest mean success", Need.SEEDS)
        return Verdict(m.value == expected)
    return Rule(f"agree if ours is {expected}; cannot tell if no seed of any variant reached 80 %, or if two or more "
                "share the highest mean success", check)


def positive_within(paper: float, tol: float) -> Rule[Measurement]:
    return Rule(f"agree if ours is > 0 and within ±{tol:g} of {paper:g}",
                lambda m: Verdict(m.value > 0 and abs(m.value - paper) <= tol))


def positive_within_share(paper: float, share: float) -> Rule[Measurement]:
    return Rule(f"agree if ours is > 0 and within ±{100 * share:g} % of {paper:g}",
                lambda m: Verdict(m.value > 0 and abs(m.value - paper) <= share * paper))


def significant_and_higher(alpha: float = 0.05) -> Rule[WelchReading]:
    return Rule(f"agree if our p < {alpha:g} and the variant's mean success is higher than bbrl's",
                lambda m: Verdict(m.higher and m.value < alpha))


def converges_faster() -> Rule[EpisodesPair]:
    def check(m: EpisodesPair) -> Verdict:
        v, b = m.variant, m.bbrl
        if v is None and b is None:
            return Verdict(None, "neither reached 80 %", Need.EPISODES)
        if v is None:
            return Verdict(False, "the variant never reached 80 %, bbrl did")
        return Verdict(b is None or v < b, "bbrl never reached 80 %" if b is None else "")
    return Rule("agree if the variant's mean curve reaches 80 % at an earlier evaluation episode than bbrl's, or "
                "it does and bbrl never does; disagree if it is later, equal, or only bbrl reaches it; "
                "cannot tell if neither reaches 80 %", check, reads_threshold=True)


def higher_at_share(share: float = HIGHER_SHARE) -> Rule[CurveShare]:
    return Rule(f"agree if the variant's mean success curve is ≥ bbrl's at ≥ {100 * share:g} % of the common "
                "evaluation points and higher on average over them",
                lambda m: Verdict(m.share >= share - EPS and m.mean_diff > 0))


def greater_than(x: float = 0.0) -> Rule[Measurement]:
    return Rule(f"agree if ours is > {x:g}: the variant's mean final success over seeds is higher than bbrl's",
                lambda m: Verdict(m.value > x))


def at_most(x: float = 0.0) -> Rule[Measurement]:
    return Rule(f"agree if ours is ≤ {x:g}: the variant's mean final success over seeds is not higher than bbrl's",
                lambda m: Verdict(m.value <= x))
