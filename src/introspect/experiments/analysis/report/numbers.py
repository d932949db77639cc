"""The summary's numbers as the report writes them ("—" where there is none)."""

from __future__ import annotations

from typing import Any

from introspect.experiments.analysis.summary import Difference, GroupSummary, StatBlock


def percent(x: Any, digits: int = 1) -> str:
    return "—" if x is None else f"{100 * x:.{digits}f} %"


def percent_ci(block: StatBlock | None) -> str:
    """A statistic of fractions as a percentage with its CI."""
    if block is None or block.mean is None:
        return "—"
    lo, hi = block.ci or (None, None)
    ci = "" if lo is None or hi is None else f" [{100 * lo:.1f}, {100 * hi:.1f}]"
    return f"{100 * block.mean:.1f} %{ci}"


def number_ci(block: StatBlock | None, digits: int = 2) -> str:
    """A statistic as a number with its CI."""
    if block is None or block.mean is None:
        return "—"
    lo, hi = block.ci or (None, None)
    ci = "" if lo is None or hi is None else f" [{lo:.{digits}f}, {hi:.{digits}f}]"
    return f"{block.mean:.{digits}f}{ci}"


def diff_pp(d: Difference | None) -> str:
    """A difference of fractions in signed percentage points with its CI."""
    if d is None or d.diff is None:
        return "—"
    lo, hi = d.ci or (None, None)
    ci = "" if lo is None or hi is None else f" [{100 * lo:+.1f}, {100 * hi:+.1f}]"
    return f"{100 * d.diff:+.1f} pp{ci}"


def p_value(p: float | None) -> str:
    """A test's p."""
    if p is None:
        return "—"
    return f"{p:.4f}" if p >= 1e-4 else f"{p:.1e}"


def episodes_to_threshold(g: GroupSummary) -> str:
    """A group's episodes to the threshold on its mean curve."""
    e = g.episodes_to_threshold
    return f"{e}" if e is not None else f"never (≤ {g.last_eval_episode})"


def episodes_to_threshold_seeds(g: GroupSummary) -> str:
    """A group's per-seed episodes to the threshold, over the seeds that reached it."""
    s = g.episodes_to_threshold_seeds
    n = g.n_seeds
    k = s.n_reached
    if not k:
        return f"— (0/{n} reached)"
    lo, hi = s.ci or (None, None)
    ci = "" if lo is None else f" [{lo:.0f}, {hi:.0f}]"
    return f"{s.mean:.0f}{ci} ({k}/{n} reached)"


def value_text(x: Any) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def wall_time(x: Any) -> str:
    """Seconds as ``1h 02m 03s`` (anything else as is)."""
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        s = int(round(x))
        h, r = divmod(s, 3600)
        m, s = divmod(r, 60)
        return f"{h}h {m:02d}m {s:02d}s" if h else f"{m}m {s:02d}s"
    return "—" if x is None else str(x)
