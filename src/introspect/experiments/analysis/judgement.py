"""What the analysis concludes from a sweep summary beyond its numbers, as records: each claim's verdict
(:class:`ClaimRow`), the scaling control's gains (:class:`ControlGain`) and the VAEs that collapsed, together a
:class:`Judgement`. :func:`~.claims.judge` makes one; the report lays it out and computes nothing."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from introspect.experiments.analysis.rules import Need
from introspect.records import JSONRecord

__all__ = ["ClaimRow", "ControlGain", "Judgement"]


@dataclass(frozen=True, kw_only=True)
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


@dataclass(frozen=True, kw_only=True)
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


@dataclass(frozen=True, kw_only=True)
class Judgement:
    """What the analysis concludes from a summary beyond its numbers: each claim's verdict, the control's
    gains, and which VAEs collapsed (``collapsed``: keyed by every noise level the summary and the claims
    name, each as they spell it; ``collapsed_levels``: the summary's collapsed VAEs, by noise), reconstruct
    worse than their data's mean (``worse_than_mean_levels``: R² < 0, by noise) or have a health record that
    could not be read (``unreadable_health``: noise level and why)."""

    claims: list[ClaimRow]
    control_gains: list[ControlGain]
    collapsed: dict[float, bool]
    collapsed_levels: tuple[float, ...]
    collapse_below: int  # fewer active units than this and a VAE counts as collapsed
    worse_than_mean_levels: tuple[float, ...] = ()
    unreadable_health: tuple[tuple[float, str], ...] = ()
