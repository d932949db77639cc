"""The report's warnings, before its first section: what makes every number below mean less than it seems.
A sweep below the scale at which any claim can be told (a wiring check), a collapsed VAE, a VAE that
reconstructs worse than its data's mean. Each is a section of one boxed paragraph."""

from __future__ import annotations

from introspect.experiments.analysis.judgement import Judgement
from introspect.experiments.analysis.readings import Undecided, block_at
from introspect.experiments.analysis.report.blocks import DAGGER, Paragraph, Section
from introspect.experiments.analysis.report.reading import noise_text
from introspect.experiments.analysis.rules import Need
from introspect.experiments.analysis.scale import scale_of
from introspect.experiments.analysis.stats import LOCK_TAIL_MIN
from introspect.experiments.analysis.summary import SweepSummary
from introspect.experiments.presets import PRESETS
from introspect.introspection.health import MIN_RECON_R2

__all__ = ["below_scale", "warning_sections"]

SCALE_NEEDS = (Need.EPISODES, Need.SEEDS, Need.BASELINE)  # what a sweep too small to tell a claim lacks


def below_scale(summary: SweepSummary, judged: Judgement) -> str | None:
    """Why this sweep is below the scale at which the paper's claims can be told (a sentence), or None: it
    ran experiment 2 and either no claim could be told and some for want of scale, or every run was too
    short for the lock rule."""
    try:
        seeds, episodes = scale_of(block_at(summary, 2, 0.0))
    except Undecided:
        return None
    scale = f"{seeds} seed(s) of {episodes} training episodes"
    if episodes < LOCK_TAIL_MIN:
        return f"{scale}: every run is shorter than the {LOCK_TAIL_MIN} episodes the lock rule needs"
    rows = judged.claims
    if all(r.agree is None for r in rows) and any(r.need in SCALE_NEEDS for r in rows):
        return f"{scale}: none of the {len(rows)} claims can be told"
    return None


def _wiring_check(summary: SweepSummary, judged: Judgement, preset: str | None) -> Section | None:
    why = below_scale(summary, judged)
    if why is None:
        return None
    told = {r.told_by for r in judged.claims if r.told_by and r.need in SCALE_NEEDS}
    smallest = next((name for name in PRESETS if name in told), None)
    then = f" The {smallest} preset is the smallest that tells them." if smallest else ""
    return Section("⚠ A wiring check, not a result", [Paragraph(
        f"WARNING: this sweep{f' (preset {preset})' if preset else ''} is below the scale at which the paper's "
        f"claims can be told ({why}). It shows that every stage runs end to end; its numbers mean nothing and "
        f"are no evidence for or against the paper.{then}", warning=True)])


def _levels(levels: tuple[float, ...]) -> str:
    return ", ".join(noise_text(n) for n in levels)


def collapsed_levels(judged: Judgement) -> str:
    """The noise levels whose VAE collapsed, as the report writes them."""
    return _levels(judged.collapsed_levels)


def _collapsed(judged: Judgement) -> Section | None:
    if not judged.collapsed_levels:
        return None
    return Section("⚠ Warning: collapsed VAE", [Paragraph(
        f"WARNING: the VAE at noise {collapsed_levels(judged)} is collapsed (fewer than "
        f"{judged.collapse_below} active latent units): its posterior is (almost) N(0, I) for every "
        "input, so the internal state carries no information. Every number of a variant that reads it (all "
        f"but bbrl) is marked {DAGGER}.", warning=True)])


def _worse_than_mean(summary: SweepSummary, judged: Judgement) -> Section | None:
    levels = judged.worse_than_mean_levels
    if not levels:
        return None
    r2 = ", ".join(f"{h.recon_r2:.3f}" for n in levels if (h := summary.vae_health_at(n)) is not None
                   and h.recon_r2 is not None)
    one = len(levels) == 1
    return Section("⚠ Warning: VAE reconstructs worse than the mean", [Paragraph(
        f"WARNING: the VAE{'' if one else 's'} at noise {_levels(levels)} reconstruct{'s' if one else ''} "
        f"{'its' if one else 'their'} data worse than predicting each dimension's mean (reconstruction R² {r2}, "
        f"below {MIN_RECON_R2:g}): the decoder has not learned the activations, so the reconstruction error "
        "(experiment 4's detector) measures that fault. The latent means the variants read may still carry "
        "information: the active units and the separation scores of Experiment 1 say how much.", warning=True)])


def _unreadable_health(judged: Judgement) -> Section | None:
    if not judged.unreadable_health:
        return None
    return Section("⚠ Warning: a VAE's health record is unreadable", [Paragraph(
        "WARNING: the health of the VAE at " + "; ".join(f"noise {noise_text(n)} could not be read ({why})"
                                                    for n, why in judged.unreadable_health)
        + ". Whether it collapsed is unknown, so the claims that read it say so. Train that VAE again, or "
        "restore its vae.json.", warning=True)])


def warning_sections(summary: SweepSummary, judged: Judgement, preset: str | None) -> list[Section]:
    """The report's warnings, in order: the wiring check, then the VAEs' faults (none: an empty list)."""
    found = (_wiring_check(summary, judged, preset), _collapsed(judged), _unreadable_health(judged),
             _worse_than_mean(summary, judged))
    return [s for s in found if s is not None]
