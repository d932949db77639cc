"""The summary's numbers as the report writes them ("—" where there is none). Each kind is a small record
of the value; its ``str()`` is the text. A table cell or a sentence holds the value, written when the
document is rendered, so the document says which number goes where and this module alone how it reads."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from introspect.experiments.analysis.report.blocks import Written
from introspect.experiments.analysis.summary import Difference, GroupSummary, StatBlock
from introspect.experiments.analysis.summary_aggregates import Improvement, Interval, TimeToLearnRecord

NONE = "—"


@dataclass(frozen=True)
class Percent(Written):
    """A fraction as a percentage."""

    x: float | None
    digits: int = 1

    def __str__(self) -> str:
        return NONE if self.x is None else f"{100 * self.x:.{self.digits}f} %"


def _with_ci(x: float | None, ci: Sequence[float | None] | None, fmt: str, scale: float = 1.0,
             unit: str = "") -> str:
    """``x`` (times ``scale``) written with ``fmt`` and its unit, then its CI where it has both ends."""
    if x is None:
        return NONE
    lo, hi = ci or (None, None)
    bracket = "" if lo is None or hi is None else f" [{scale * lo:{fmt}}, {scale * hi:{fmt}}]"
    return f"{scale * x:{fmt}}{unit}{bracket}"


@dataclass(frozen=True)
class PercentCI(Written):
    """A statistic of fractions as a percentage with its CI."""

    stat: StatBlock | None

    def __str__(self) -> str:
        return NONE if self.stat is None else _with_ci(self.stat.mean, self.stat.ci, ".1f", 100, " %")


@dataclass(frozen=True)
class NumberCI(Written):
    """A statistic as a number with its CI."""

    stat: StatBlock | None
    digits: int = 2

    def __str__(self) -> str:
        return NONE if self.stat is None else _with_ci(self.stat.mean, self.stat.ci, f".{self.digits}f")


@dataclass(frozen=True)
class PointsCI(Written):
    """A difference of fractions in signed percentage points with its CI."""

    d: Difference | None

    def __str__(self) -> str:
        return NONE if self.d is None else _with_ci(self.d.diff, self.d.ci, "+.1f", 100, " pp")


@dataclass(frozen=True)
class ValueCI(Written):
    """A difference of values, signed, with its CI (two decimals)."""

    d: Difference | None

    def __str__(self) -> str:
        return NONE if self.d is None else _with_ci(self.d.diff, self.d.ci, "+.2f")


@dataclass(frozen=True)
class PValue(Written):
    """A test's p."""

    p: float | None

    def __str__(self) -> str:
        if self.p is None:
            return NONE
        return f"{self.p:.4f}" if self.p >= 1e-4 else f"{self.p:.1e}"


@dataclass(frozen=True)
class EpisodesToThreshold(Written):
    """A group's episodes to the threshold on its mean curve."""

    group: GroupSummary

    def __str__(self) -> str:
        e = self.group.episodes_to_threshold
        return f"{e}" if e is not None else f"never (≤ {self.group.last_eval_episode})"


@dataclass(frozen=True)
class SeedEpisodesToThreshold(Written):
    """A group's per-seed episodes to the threshold, over the seeds that reached it."""

    group: GroupSummary

    def __str__(self) -> str:
        s, n = self.group.episodes_to_threshold_seeds, self.group.n_seeds
        k = s.n_reached
        if not k:
            return f"{NONE} (0/{n} reached)"
        lo, hi = s.ci or (None, None)
        ci = "" if lo is None else f" [{lo:.0f}, {hi:.0f}]"
        return f"{s.mean:.0f}{ci} ({k}/{n} reached)"


@dataclass(frozen=True)
class IntervalPercent(Written):
    """An aggregate of fractions (IQM, optimality gap) as a percentage with its CI."""

    x: Interval | None

    def __str__(self) -> str:
        return NONE if self.x is None else _with_ci(self.x.value, self.x.ci, ".1f", 100, " %")


@dataclass(frozen=True)
class Probability(Written):
    """A probability (of improvement) with its CI, two decimals."""

    x: Interval | None

    def __str__(self) -> str:
        return NONE if self.x is None else _with_ci(self.x.value, self.x.ci, ".2f")


@dataclass(frozen=True)
class Improvements(Written):
    """P(improvement) on final and on mean success, as ``final / mean``."""

    p: Improvement | None

    def __str__(self) -> str:
        return NONE if self.p is None else f"{Probability(self.p.final)} / {Probability(self.p.mean)}"


@dataclass(frozen=True)
class MedianTimeToLearn(Written):
    """The median time to learn with its CI, and how many seeds learned."""

    t: TimeToLearnRecord | None

    def __str__(self) -> str:
        t = self.t
        if t is None:
            return NONE
        learned = f"{t.learned}/{t.runs} learned"
        if t.median is None:
            return f"not reached ({learned})"
        lo, hi = t.median_ci
        ci = f" [{'not reached' if lo is None else f'{lo:.0f}'}, {'not reached' if hi is None else f'{hi:.0f}'}]"
        return f"{t.median:.0f}{ci} ({learned})"


@dataclass(frozen=True)
class Plain(Written):
    """A recorded value as it is (a float to 4 significant digits)."""

    x: Any
    fmt: str = ""  # a format of its own, for a number ("" : as above)

    def __str__(self) -> str:
        x = self.x
        if x is None:
            return NONE
        if self.fmt and isinstance(x, (int, float)) and not isinstance(x, bool):
            return f"{x:{self.fmt}}"
        if isinstance(x, float):
            return f"{x:.4g}"
        return str(x)


@dataclass(frozen=True)
class WallTime(Written):
    """Seconds as ``1h 02m 03s`` (anything else as is)."""

    x: Any

    def __str__(self) -> str:
        if isinstance(self.x, (int, float)) and not isinstance(self.x, bool):
            s = int(round(self.x))
            h, r = divmod(s, 3600)
            m, s = divmod(r, 60)
            return f"{h}h {m:02d}m {s:02d}s" if h else f"{m}m {s:02d}s"
        return NONE if self.x is None else str(self.x)
