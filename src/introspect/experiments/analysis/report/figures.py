"""The report's figures, drawn with matplotlib's Agg canvas (no pyplot global state) from a sweep summary,
and their names, order and captions."""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from introspect.experiments.analysis.report import aggregate_figures as agg
from introspect.experiments.analysis.report.reading import in_report_order, noise_text, variant_color, variant_label
from introspect.experiments.analysis.results import DECISION_POINTS
from introspect.experiments.analysis.summary import BASELINE, CONTROL, GroupSummary, StatBlock, SweepSummary
from introspect.fileio import atomic_write_bytes

FIGURE_ORDER = ("fig3_bbrl_success", "fig4_tsne", "vae_kl_per_dim", "fig5_variants_success", "fig6_state_values",
                "fig7_noise", "final_success_bars", "train_reward", agg.PROFILE, agg.IQM_CURVE, agg.TIME_TO_LEARN,
                "exp4_monitor", "video")
EXP4_FIGURE = "exp4_monitor"  # the monitor's figure of one record, copied from the sweep
CAPTIONS = {
    "fig3_bbrl_success": "Paper Fig. 3 — original BBRL actor-critic success over training "
                         "(mean ± std over seeds, each seed a thin line; dashed line: 80 %).",
    "fig4_tsne": "Paper Fig. 4 — experiment 1: two-component t-SNE of the VAE latent space, "
                 "coloured by behaviour.",
    "vae_kl_per_dim": "Not in the paper — VAE health: mean KL(q(z_d|x) ‖ N(0, 1)) of each latent dimension, "
                      "sorted, one line per noise level (a collapsed latent is flat at 0).",
    "fig5_variants_success": "Paper Fig. 5 — experiment 2: average success of each internal-state variant "
                             "(2A–2D) beside BBRL and the scaling control (mean ± std over seeds; "
                             "each seed of the panel's variant a thin line).",
    "fig6_state_values": "Paper Fig. 6 — critic state values at the approach, grasp and retract decision "
                         "points over training (mean over seeds of a 50-episode moving average).",
    "fig7_noise": "Paper Fig. 7 — experiment 3: success under input noise, one panel per noise level "
                  "(mean ± std over seeds, each seed a thin line).",
    "final_success_bars": "Not in the paper — final success and mean success over training per variant, "
                          "with 95 % bootstrap confidence intervals over seeds.",
    "train_reward": "Not in the paper — training episode reward (mean over seeds of a 50-episode moving average).",
    EXP4_FIGURE: "Not in the paper — experiment 4: the VAE's reading (reconstruction error, KL, a few latent "
                 "means) of one succeeding and one failing monitored episode, aligned at the decision points.",
    "video": "Not in the paper — one episode of the trained system.",
    **agg.CAPTIONS,
}


def caption(path: Path) -> str:
    """The caption of a figure file, by its name (an unknown name: the name in words)."""
    return CAPTIONS.get(path.stem, path.stem.replace("_", " "))


# --------------------------------------------------------------------------- helpers


def _nan(values: Sequence[Any]) -> np.ndarray:
    return np.asarray([math.nan if v is None else v for v in values], dtype=float)


def _percent(share: float | None) -> float:
    return math.nan if share is None else 100 * share


def _exp2_variants(summary: SweepSummary) -> dict[str, GroupSummary]:
    return dict(summary.experiment2.variants) if summary.experiment2 is not None else {}


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())
    return path


def _success_band(ax: Axes, g: GroupSummary, color: str, label: str, seeds: bool = True, band: bool = True) -> None:
    """Mean ± std over seeds, and (``seeds``) each seed's own curve as a thin line under it."""
    x = np.asarray(g.eval_episodes, dtype=float)
    m, s = 100 * _nan(g.success_mean), 100 * _nan(g.success_std)
    if seeds:
        for row in g.success_per_seed:
            if len(row) == len(x):
                ax.plot(x, 100 * _nan(row), color=color, lw=0.6, alpha=0.35, zorder=1)
    ax.plot(x, m, color=color, label=f"{label} (n={g.n_seeds})", lw=1.8 if band else 1.2,
            ls="-" if band else "--", zorder=3)
    if band:
        ax.fill_between(x, np.clip(m - s, 0, 100), np.clip(m + s, 0, 100), color=color, alpha=0.15, lw=0, zorder=2)


def _style_success(ax: Axes, threshold: float = 0.8) -> None:
    ax.axhline(100 * threshold, color="k", ls="--", lw=0.8, alpha=0.6)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("training episodes")
    ax.set_ylabel("success (%)")
    ax.grid(alpha=0.3)


# --------------------------------------------------------------------------- figures (each None without its data)


def _fig3(summary: SweepSummary) -> Figure | None:
    g = _exp2_variants(summary).get(BASELINE)
    if g is None or not g.eval_episodes:
        return None
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    _success_band(ax, g, variant_color(BASELINE), variant_label(BASELINE))
    thr = summary.threshold
    if g.episodes_to_threshold is not None:
        ax.axvline(g.episodes_to_threshold, color="k", ls=":", lw=0.8)
    _style_success(ax, thr)
    ax.set_title("BBRL success (experiment 2, no noise)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return fig


def _fig5(summary: SweepSummary) -> Figure | None:
    variants = _exp2_variants(summary)
    others = [v for v in in_report_order(variants) if v != BASELINE and variants[v].eval_episodes]
    if not others:
        return None
    ncols = 2 if len(others) > 1 else 1
    nrows = max(1, math.ceil(len(others) / ncols))
    fig = Figure(figsize=(5.2 * ncols, 3.6 * nrows))
    thr = summary.threshold
    base, ctl = variants.get(BASELINE), variants.get(CONTROL)
    for i, v in enumerate(others):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        if base is not None and base.eval_episodes:
            _success_band(ax, base, variant_color(BASELINE), variant_label(BASELINE), seeds=False)
        if v != CONTROL and ctl is not None and ctl.eval_episodes:
            _success_band(ax, ctl, variant_color(CONTROL), variant_label(CONTROL), seeds=False, band=False)
        _success_band(ax, variants[v], variant_color(v, i), variant_label(v))
        _style_success(ax, thr)
        ax.set_title(variant_label(v))
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return fig


def _fig6(summary: SweepSummary) -> Figure | None:
    variants = _exp2_variants(summary)
    have = [v for v in in_report_order(variants) if variants[v].value_curves.episodes]
    if not have:
        return None
    fig = Figure(figsize=(14, 3.8))
    for k, d in enumerate(DECISION_POINTS):
        ax = fig.add_subplot(1, 3, k + 1)
        for i, v in enumerate(have):
            vc = variants[v].value_curves
            ax.plot(np.asarray(vc.episodes, float), _nan(vc.at(d)), color=variant_color(v, i), lw=1.3,
                    label=variant_label(v))
        ax.set_title(f"V({d})")
        ax.set_xlabel("training episodes")
        ax.set_ylabel("state value")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _fig7(summary: SweepSummary) -> Figure | None:
    blocks = [b for b in summary.experiment3.by_noise if b.variants] if summary.experiment3 is not None else []
    if not blocks:
        return None
    fig = Figure(figsize=(6.0 * len(blocks), 4.0))
    thr = summary.threshold
    for j, block in enumerate(blocks):
        ax = fig.add_subplot(1, len(blocks), j + 1)
        variants = block.variants
        for i, v in enumerate(in_report_order(variants)):
            if variants[v].eval_episodes:
                _success_band(ax, variants[v], variant_color(v, i), variant_label(v))
        _style_success(ax, thr)
        ax.set_title(f"noise {noise_text(block.noise)}")
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return fig


def _vae_kl(summary: SweepSummary) -> Figure | None:
    items = [(vae.noise, vae.health) for vae in summary.vae or [] if vae.health and vae.health.kl_per_dim]
    if not items:
        return None
    fig = Figure(figsize=(5.6, 3.4))
    ax = fig.add_subplot(1, 1, 1)
    for i, (noise, h) in enumerate(items):
        kl = np.sort(_nan(h.kl_per_dim or []))[::-1]
        active = "?" if h.active_units is None else h.active_units
        latent = kl.size if h.latent is None else h.latent
        ax.plot(np.arange(1, kl.size + 1), kl, marker=".", ms=3, lw=1.2, color=f"C{i}",
                label=f"noise {noise_text(noise)}: {active}/{latent} active")
    ax.set_xlabel("latent dimension (sorted by KL)")
    ax.set_ylabel("mean KL per dimension (nats)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("VAE latent usage")
    fig.tight_layout()
    return fig


def _bars(summary: SweepSummary) -> Figure | None:
    variants = _exp2_variants(summary)
    names = [v for v in in_report_order(variants) if variants[v].final_success.mean is not None]
    if not names:
        return None
    fig = Figure(figsize=(1.6 * len(names) + 3, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(names))
    w = 0.38
    final: list[StatBlock] = [variants[v].final_success for v in names]
    mean: list[StatBlock] = [variants[v].mean_success for v in names]
    for off, blocks, title, alpha in ((-w / 2, final, "final success", 0.95),
                                      (w / 2, mean, "mean success over training", 0.5)):
        means = np.array([_percent(b.mean) for b in blocks])
        lo = np.array([_percent(b.ci[0] if b.ci[0] is not None else b.mean) for b in blocks])
        hi = np.array([_percent(b.ci[1] if b.ci[1] is not None else b.mean) for b in blocks])
        err = np.vstack([np.maximum(means - lo, 0), np.maximum(hi - means, 0)])
        ax.bar(x + off, means, w, yerr=err, capsize=4, alpha=alpha, label=title,
               color=[variant_color(v, i) for i, v in enumerate(names)], edgecolor="k", lw=0.5)
    ax.set_xticks(x)
    ax.set_xticklabels([variant_label(v) for v in names], rotation=15, fontsize=8)
    ax.set_ylabel("success (%)  — 95 % bootstrap CI")
    ax.set_ylim(0, 118)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="upper center", ncol=2)
    ax.set_title("Experiment 2: final (solid) and mean (light) success")
    fig.tight_layout()
    return fig


def _reward(summary: SweepSummary) -> Figure | None:
    variants = _exp2_variants(summary)
    have = [v for v in in_report_order(variants) if variants[v].train_curves.episodes]
    if not have:
        return None
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    for i, v in enumerate(have):
        tc = variants[v].train_curves
        ax.plot(np.asarray(tc.episodes, float), _nan(tc.reward), color=variant_color(v, i), lw=1.3,
                label=variant_label(v))
    ax.set_xlabel("training episodes")
    ax.set_ylabel("episode reward (moving average)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Training reward (experiment 2)")
    fig.tight_layout()
    return fig


def make_figures(summary: SweepSummary, figures_dir: str | Path,
                 extra_images: Mapping[str, str | Path | None] | None = None) -> list[Path]:
    """Draw every figure whose data the summary holds into ``figures_dir`` and copy
    the extra images (``{"fig4_tsne": png, "video": gif}``; missing paths are
    skipped) there as ``NAME<suffix>``. Returns the paths in report order."""
    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    made: dict[str, Path] = {}
    for name, fn in (("fig3_bbrl_success", _fig3), ("vae_kl_per_dim", _vae_kl), ("fig5_variants_success", _fig5),
                     ("fig6_state_values", _fig6), ("fig7_noise", _fig7),
                     ("final_success_bars", _bars), ("train_reward", _reward), (agg.PROFILE, agg.profile_figure),
                     (agg.IQM_CURVE, agg.iqm_curve_figure), (agg.TIME_TO_LEARN, agg.time_to_learn_figure)):
        fig = fn(summary)
        if fig is not None:
            made[name] = _save(fig, out / f"{name}.png")
    for name, src in sorted((extra_images or {}).items()):
        if not src or not Path(src).is_file():
            continue
        src = Path(src)
        dst = out / f"{name}{src.suffix.lower()}"
        if not (dst.exists() and dst.resolve() == src.resolve()):
            atomic_write_bytes(dst, src.read_bytes())
        made[name] = dst
    order = {n: i for i, n in enumerate(FIGURE_ORDER)}
    return [made[n] for n in sorted(made, key=lambda n: (order.get(n, len(order)), n))]
