"""What a claim that cannot be told at a sweep's scale needs, and which preset runs it.

A rule's :class:`~.rules.Verdict` says what it lacks (:class:`~.rules.Need`: more episodes, more seeds, a
baseline that learns, runs not made); :func:`preset_that_tells` finds the first preset of
:data:`~.presets.PRESETS` that runs it at no smaller a scale than the sweep's.
"""

from __future__ import annotations

from introspect.choreographer import PAPER_VARIANTS
from introspect.experiments.analysis.rules import Need, Verdict
from introspect.experiments.analysis.summary import NoiseBlock, same_noise
from introspect.experiments.presets import PRESETS

__all__ = ["preset_that_tells", "scale_of", "told_by_text"]


def scale_of(block: NoiseBlock) -> tuple[int, int]:
    """The seeds and the training episodes a sweep ran at one experiment and noise level: the largest over
    its variants (0, 0 when it ran none)."""
    groups = list(block.variants.values())
    return (max((g.n_seeds for g in groups), default=0),
            max((g.last_eval_episode or 0 for g in groups), default=0))


def preset_that_tells(experiment: int, noise: float, variants: tuple[str, ...], verdict: Verdict, seeds: int,
                      episodes: int) -> str | None:
    """The first preset (in :data:`PRESETS` order) that runs what the verdict needs at the claim's
    experiment and noise level: the claim's variants, at no smaller a scale than this sweep's, with more
    episodes or seeds than it (at least ``at_least``), or for a baseline that did not learn, more of
    either."""
    for name, p in PRESETS.items():
        if experiment == 2:
            p_seeds, p_episodes, p_variants = p.exp2_seeds, p.episodes, p.exp2_variants
        else:
            if not any(same_noise(noise, n) for n in p.exp3_noise) or p.exp3_seeds <= 0:
                continue
            p_seeds, p_episodes, p_variants = p.exp3_seeds, p.exp3_episodes or p.episodes, p.exp3_variants
        if not set(variants) <= set(p_variants) and variants != PAPER_VARIANTS:
            continue
        if p_seeds < seeds or p_episodes < episodes:  # never a smaller scale than this sweep's
            continue
        need, at_least = verdict.need, verdict.at_least or 0
        if need is Need.EPISODES and p_episodes > episodes and p_episodes >= at_least:
            return name
        if need is Need.SEEDS and p_seeds > seeds and p_seeds >= at_least:
            return name
        if need is Need.BASELINE and (p_seeds, p_episodes) != (seeds, episodes):
            return name
        if need is Need.RUN:
            return name
    return None


def told_by_text(preset: str | None, verdict: Verdict) -> str:
    if preset is not None:
        return {Need.EPISODES: f"the {preset} preset runs more episodes",
                Need.SEEDS: f"the {preset} preset runs more seeds",
                Need.BASELINE: f"the {preset} preset runs more seeds or episodes, which may let bbrl learn",
                }.get(verdict.need, f"the {preset} preset runs it") if verdict.need else f"the {preset} preset"
    if verdict.need is Need.EPISODES and verdict.at_least:
        return f"no preset runs {verdict.at_least} episodes: reproduce --episodes {verdict.at_least}"
    return "no preset runs more of it"
