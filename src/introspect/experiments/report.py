"""Figures and the HTML / Markdown report, pure functions of a sweep summary.

``summary`` is what :func:`introspect.experiments.stats.summarize_sweep` returns
(equivalently, ``summary.json`` loaded back), so ``introspect report DIR`` can
rebuild the same report from finished runs. Figures are drawn with matplotlib's
Agg canvas (no pyplot global state); ``report.html`` is self-contained (images
as base64 data URIs, inline CSS, no external resources). Every file is written
atomically (temp file in the same folder + ``os.replace``).
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from introspect.experiments.claims import control_gains, evaluate_claims
from introspect.experiments.results import DECISION_POINTS
from introspect.experiments.stats import LOCK_RULE, to_jsonable
from introspect.experiments.summary import (
    BASELINE,
    CONTROL,
    VARIANT_LABELS,
    VARIANT_ORDER,
    collapse_threshold,
    vae_collapsed,
)
from introspect.fileio import atomic_write_bytes, atomic_write_text

FAILED_LABEL = "FAILED: "  # the first cell of a failed run's row (the HTML marks such rows)
REPORT_HTML, REPORT_MD, SUMMARY_JSON = "report.html", "report.md", "summary.json"  # in the sweep's folder

__all__ = ["CAPTIONS", "FIGURE_ORDER", "build_report", "make_figures", "write_report", "write_summary"]

COLORS = {"bbrl": "#444444", "bbrl_scaled": "#8c564b", "means_fe": "#1f77b4", "means": "#ff7f0e",
          "means_logvar": "#2ca02c", "sample": "#d62728"}
DAGGER = "†"
FIGURE_ORDER = ("fig3_bbrl_success", "fig4_tsne", "vae_kl_per_dim", "fig5_variants_success", "fig6_state_values",
                "fig7_noise", "final_success_bars", "train_reward", "video")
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
    "video": "Not in the paper — one episode of the trained system.",
}
_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".svg": "image/svg+xml", ".webp": "image/webp"}


# --------------------------------------------------------------------------- helpers


def _label(v: str) -> str:
    return VARIANT_LABELS.get(v, v)


def _color(v: str, i: int = 0) -> str:
    return COLORS.get(v, f"C{(i + 5) % 10}")


def _ordered(variants: Mapping[str, Any]) -> list[str]:
    return sorted(variants, key=lambda v: (VARIANT_ORDER.index(v) if v in VARIANT_ORDER else 99, v))


def _nan(values: Sequence[Any]) -> np.ndarray:
    return np.asarray([math.nan if v is None else v for v in values], dtype=float)


def _exp2_variants(summary: Mapping) -> dict[str, Any]:
    return dict((summary.get("experiment2") or {}).get("variants") or {})


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())
    return path


def _success_band(ax, g: Mapping, color: str, label: str, seeds: bool = True, band: bool = True) -> None:
    """Mean ± std over seeds, and (``seeds``) each seed's own curve as a thin line under it."""
    x = np.asarray(g["eval_episodes"], dtype=float)
    m, s = 100 * _nan(g["success_mean"]), 100 * _nan(g["success_std"])
    if seeds:
        for row in g.get("success_per_seed") or []:
            if len(row) == len(x):
                ax.plot(x, 100 * _nan(row), color=color, lw=0.6, alpha=0.35, zorder=1)
    ax.plot(x, m, color=color, label=f"{label} (n={g['n_seeds']})", lw=1.8 if band else 1.2,
            ls="-" if band else "--", zorder=3)
    if band:
        ax.fill_between(x, np.clip(m - s, 0, 100), np.clip(m + s, 0, 100), color=color, alpha=0.15, lw=0, zorder=2)


def _style_success(ax, threshold: float = 0.8) -> None:
    ax.axhline(100 * threshold, color="k", ls="--", lw=0.8, alpha=0.6)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("training episodes")
    ax.set_ylabel("success (%)")
    ax.grid(alpha=0.3)


# --------------------------------------------------------------------------- figures


def _fig3(summary: Mapping, out: Path) -> Path | None:
    g = _exp2_variants(summary).get(BASELINE)
    if not g or not g.get("eval_episodes"):
        return None
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    _success_band(ax, g, _color(BASELINE), _label(BASELINE))
    thr = summary.get("threshold", 0.8)
    if g.get("episodes_to_threshold") is not None:
        ax.axvline(g["episodes_to_threshold"], color="k", ls=":", lw=0.8)
    _style_success(ax, thr)
    ax.set_title("BBRL success (experiment 2, no noise)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return _save(fig, out / "fig3_bbrl_success.png")


def _fig5(summary: Mapping, out: Path) -> Path | None:
    variants = _exp2_variants(summary)
    others = [v for v in _ordered(variants) if v != BASELINE and variants[v].get("eval_episodes")]
    if not others:
        return None
    ncols = 2 if len(others) > 1 else 1
    nrows = max(1, math.ceil(len(others) / ncols))
    fig = Figure(figsize=(5.2 * ncols, 3.6 * nrows))
    thr = summary.get("threshold", 0.8)
    base, ctl = variants.get(BASELINE), variants.get(CONTROL)
    for i, v in enumerate(others):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        if base and base.get("eval_episodes"):
            _success_band(ax, base, _color(BASELINE), _label(BASELINE), seeds=False)
        if v != CONTROL and ctl and ctl.get("eval_episodes"):
            _success_band(ax, ctl, _color(CONTROL), _label(CONTROL), seeds=False, band=False)
        _success_band(ax, variants[v], _color(v, i), _label(v))
        _style_success(ax, thr)
        ax.set_title(_label(v))
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return _save(fig, out / "fig5_variants_success.png")


def _fig6(summary: Mapping, out: Path) -> Path | None:
    variants = _exp2_variants(summary)
    have = [v for v in _ordered(variants) if (variants[v].get("value_curves") or {}).get("episodes")]
    if not have:
        return None
    fig = Figure(figsize=(14, 3.8))
    for k, d in enumerate(DECISION_POINTS):
        ax = fig.add_subplot(1, 3, k + 1)
        for i, v in enumerate(have):
            vc = variants[v]["value_curves"]
            ax.plot(np.asarray(vc["episodes"], float), _nan(vc[d]), color=_color(v, i), lw=1.3, label=_label(v))
        ax.set_title(f"V({d})")
        ax.set_xlabel("training episodes")
        ax.set_ylabel("state value")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, out / "fig6_state_values.png")


def _fig7(summary: Mapping, out: Path) -> Path | None:
    exp3 = summary.get("experiment3") or {}
    by_noise = exp3.get("by_noise") or {}
    keys = sorted(by_noise, key=float)
    keys = [k for k in keys if (by_noise[k].get("variants") or {})]
    if not keys:
        return None
    fig = Figure(figsize=(6.0 * len(keys), 4.0))
    thr = summary.get("threshold", 0.8)
    for j, k in enumerate(keys):
        ax = fig.add_subplot(1, len(keys), j + 1)
        variants = by_noise[k]["variants"]
        for i, v in enumerate(_ordered(variants)):
            if variants[v].get("eval_episodes"):
                _success_band(ax, variants[v], _color(v, i), _label(v))
        _style_success(ax, thr)
        ax.set_title(f"noise {100 * float(k):g} %")
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return _save(fig, out / "fig7_noise.png")


def _vae_health_items(summary: Mapping) -> list[tuple[str, Mapping]]:
    """[(noise key, health)] of ``summary["vae"]``, by noise level."""
    vae = summary.get("vae") or {}

    def level(k: str) -> float:
        try:
            return float(str(k).replace("noise_", ""))
        except ValueError:
            return math.inf
    return [(k, vae[k]) for k in sorted(vae, key=lambda k: (level(k), k)) if isinstance(vae[k], Mapping)]


def _noise_text(k: str) -> str:
    try:
        return f"{100 * float(str(k).replace('noise_', '')):g} %"
    except ValueError:
        return str(k)


def _vae_kl(summary: Mapping, out: Path) -> Path | None:
    items = [(k, h) for k, h in _vae_health_items(summary) if h.get("kl_per_dim")]
    if not items:
        return None
    fig = Figure(figsize=(5.6, 3.4))
    ax = fig.add_subplot(1, 1, 1)
    for i, (k, h) in enumerate(items):
        kl = np.sort(_nan(h["kl_per_dim"]))[::-1]
        ax.plot(np.arange(1, kl.size + 1), kl, marker=".", ms=3, lw=1.2, color=f"C{i}",
                label=f"noise {_noise_text(k)}: {h.get('active_units', '?')}/{h.get('latent', kl.size)} active")
    ax.set_xlabel("latent dimension (sorted by KL)")
    ax.set_ylabel("mean KL per dimension (nats)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("VAE latent usage")
    fig.tight_layout()
    return _save(fig, out / "vae_kl_per_dim.png")


def _bars(summary: Mapping, out: Path) -> Path | None:
    variants = _exp2_variants(summary)
    names = [v for v in _ordered(variants) if (variants[v].get("final_success") or {}).get("mean") is not None]
    if not names:
        return None
    fig = Figure(figsize=(1.6 * len(names) + 3, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(names))
    w = 0.38
    for off, key, title, alpha in ((-w / 2, "final_success", "final success", 0.95),
                                   (w / 2, "mean_success", "mean success over training", 0.5)):
        means = np.array([100 * variants[v][key]["mean"] for v in names])
        lo = np.array([100 * (variants[v][key]["ci"][0] if variants[v][key]["ci"][0] is not None
                              else variants[v][key]["mean"]) for v in names])
        hi = np.array([100 * (variants[v][key]["ci"][1] if variants[v][key]["ci"][1] is not None
                              else variants[v][key]["mean"]) for v in names])
        err = np.vstack([np.maximum(means - lo, 0), np.maximum(hi - means, 0)])
        ax.bar(x + off, means, w, yerr=err, capsize=4, alpha=alpha, label=title,
               color=[_color(v, i) for i, v in enumerate(names)], edgecolor="k", lw=0.5)
    ax.set_xticks(x)
    ax.set_xticklabels([_label(v) for v in names], rotation=15, fontsize=8)
    ax.set_ylabel("success (%)  — 95 % bootstrap CI")
    ax.set_ylim(0, 118)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="upper center", ncol=2)
    ax.set_title("Experiment 2: final (solid) and mean (light) success")
    fig.tight_layout()
    return _save(fig, out / "final_success_bars.png")


def _reward(summary: Mapping, out: Path) -> Path | None:
    variants = _exp2_variants(summary)
    have = [v for v in _ordered(variants) if (variants[v].get("train_curves") or {}).get("episodes")]
    if not have:
        return None
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    for i, v in enumerate(have):
        tc = variants[v]["train_curves"]
        ax.plot(np.asarray(tc["episodes"], float), _nan(tc["reward"]), color=_color(v, i), lw=1.3, label=_label(v))
    ax.set_xlabel("training episodes")
    ax.set_ylabel("episode reward (moving average)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Training reward (experiment 2)")
    fig.tight_layout()
    return _save(fig, out / "train_reward.png")


def make_figures(summary: Mapping, figures_dir: str | Path,
                 extra_images: Mapping[str, str | Path | None] | None = None) -> list[Path]:
    """Draw every figure whose data the summary holds into ``figures_dir`` and copy
    the extra images (``{"fig4_tsne": png, "video": gif}``; missing paths are
    skipped) there as ``NAME<suffix>``. Returns the paths in report order."""
    out = Path(figures_dir)
    out.mkdir(parents=True, exist_ok=True)
    made: dict[str, Path] = {}
    for name, fn in (("fig3_bbrl_success", _fig3), ("vae_kl_per_dim", _vae_kl), ("fig5_variants_success", _fig5),
                     ("fig6_state_values", _fig6), ("fig7_noise", _fig7),
                     ("final_success_bars", _bars), ("train_reward", _reward)):
        p = fn(summary, out)
        if p is not None:
            made[name] = p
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


# --------------------------------------------------------------------------- report content


def _pct(x: Any, digits: int = 1) -> str:
    return "—" if x is None else f"{100 * x:.{digits}f} %"


def _pct_ci(block: Mapping | None) -> str:
    if not block or block.get("mean") is None:
        return "—"
    lo, hi = block.get("ci") or [None, None]
    ci = "" if lo is None or hi is None else f" [{100 * lo:.1f}, {100 * hi:.1f}]"
    return f"{100 * block['mean']:.1f} %{ci}"


def _num_ci(block: Mapping | None, digits: int = 2) -> str:
    if not block or block.get("mean") is None:
        return "—"
    lo, hi = block.get("ci") or [None, None]
    ci = "" if lo is None or hi is None else f" [{lo:.{digits}f}, {hi:.{digits}f}]"
    return f"{block['mean']:.{digits}f}{ci}"


def _diff_pp(d: Mapping | None) -> str:
    if not d or d.get("diff") is None:
        return "—"
    lo, hi = d.get("ci") or [None, None]
    ci = "" if lo is None or hi is None else f" [{100 * lo:+.1f}, {100 * hi:+.1f}]"
    return f"{100 * d['diff']:+.1f} pp{ci}"


def _p(w: Mapping | None) -> str:
    if not w or w.get("p") is None:
        return "—"
    p = w["p"]
    return f"{p:.4f}" if p >= 1e-4 else f"{p:.1e}"


def _episodes(g: Mapping) -> str:
    e = g.get("episodes_to_threshold")
    return f"{e}" if e is not None else f"never (≤ {g.get('last_eval_episode')})"


def _episodes_seeds(g: Mapping) -> str:
    s = g.get("episodes_to_threshold_seeds") or {}
    n = g.get("n_seeds")
    k = s.get("n_reached", 0)
    if not k:
        return f"— (0/{n} reached)"
    lo, hi = s.get("ci") or [None, None]
    ci = "" if lo is None else f" [{lo:.0f}, {hi:.0f}]"
    return f"{s['mean']:.0f}{ci} ({k}/{n} reached)"


def _fmt_value(x: Any) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _verdict(agree: bool | None) -> str:
    return {True: "agree", False: "disagree", None: "cannot tell"}[agree]


def _wall(x: Any) -> str:
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        s = int(round(x))
        h, r = divmod(s, 3600)
        m, s = divmod(r, 60)
        return f"{h}h {m:02d}m {s:02d}s" if h else f"{m}m {s:02d}s"
    return "—" if x is None else str(x)


def _mark(v: str, collapsed: bool) -> str:
    """The variant's label, with † when it reads a collapsed VAE (every variant but bbrl)."""
    return f"{_label(v)} {DAGGER}" if collapsed and v != BASELINE else _label(v)


def _seed_counts(g: Mapping) -> tuple[str, str]:
    o = g.get("seed_outcomes") or {}
    if not o:
        return "—", "—"
    n = o.get("n", g.get("n_seeds"))
    locked = f"{o.get('locked', 0)}/{n}" + (f" ({o['undecided']} too short to tell)" if o.get("undecided") else "")
    return f"{o.get('reached', 0)}/{n}", locked


def _variant_table(block: Mapping, full: bool, collapsed: bool = False) -> tuple[list[str], list[list[str]]]:
    variants = block.get("variants") or {}
    welch = block.get("welch_vs_bbrl") or {}
    diffs = block.get("differences_vs_bbrl") or {}
    ctl = CONTROL in variants
    welch_c = block.get("welch_vs_bbrl_scaled") or {}
    diffs_c = block.get("differences_vs_bbrl_scaled") or {}
    header = ["variant", "seeds", "episodes to 80 % (mean curve)", "per-seed episodes to 80 % [CI]",
              "seeds reaching 80 %", "locked seeds", "final success [CI]", "mean success [CI]"]
    if full:
        header += [f"mean V({d}) [CI]" for d in DECISION_POINTS]
    header += ["gain vs bbrl (mean success)", "Welch p vs bbrl"]
    if ctl:
        header += ["gain vs control (mean success)", "Welch p vs control"]
    rows = []
    for v in _ordered(variants):
        g = variants[v]
        row = [_mark(v, collapsed), str(g.get("n_seeds")), _episodes(g), _episodes_seeds(g), *_seed_counts(g),
               _pct_ci(g.get("final_success")), _pct_ci(g.get("mean_success"))]
        if full:
            row += [_num_ci((g.get("state_values") or {}).get(d)) for d in DECISION_POINTS]
        if v == BASELINE:
            row += ["(baseline)", "(baseline)"]
        else:
            row += [_diff_pp((diffs.get(v) or {}).get("mean_success_gain")), _p(welch.get(v))]
        if ctl:
            row += (["(control)", "(control)"] if v == CONTROL else ["—", "—"] if v == BASELINE else
                    [_diff_pp((diffs_c.get(v) or {}).get("mean_success_gain")), _p(welch_c.get(v))])
        rows.append(row)
    return header, rows


def _value_diff_table(block: Mapping, collapsed: bool = False) -> tuple[list[str], list[list[str]]] | None:
    diffs = block.get("differences_vs_bbrl") or {}
    if not diffs:
        return None
    header = ["variant", "final success gain [CI]"] + [f"Δ mean V({d}) [CI]" for d in DECISION_POINTS]
    rows = []
    for v in _ordered(diffs):
        d = diffs[v]
        sv = d.get("state_value_diff") or {}
        row = [_mark(v, collapsed), _diff_pp(d.get("final_success_gain"))]
        for p in DECISION_POINTS:
            x = sv.get(p) or {}
            if x.get("diff") is None:
                row.append("—")
            else:
                lo, hi = x.get("ci") or [None, None]
                ci = "" if lo is None or hi is None else f" [{lo:+.2f}, {hi:+.2f}]"
                row.append(f"{x['diff']:+.2f}{ci}")
        rows.append(row)
    return header, rows


def _figure_caption(path: Path) -> str:
    return CAPTIONS.get(path.stem, path.stem.replace("_", " "))


def _footnote(noises: Sequence[str], below: int) -> tuple:
    return ("p", f"{DAGGER} Reads a collapsed VAE (noise {', '.join(noises)}: fewer than {below} "
                 "active latent units, see Experiment 1): this number measures a degenerate, (almost) "
                 "information-free input, not the paper's internal state.")


def _collapsed_levels(summary: Mapping) -> list[str]:
    return [_noise_text(k) for k, h in _vae_health_items(summary)
            if vae_collapsed(summary, float(str(k).replace("noise_", "")))]


def _claims_items(summary: Mapping) -> list[tuple]:
    cmp_rows = evaluate_claims(summary)
    counts = {v: sum(1 for r in cmp_rows if r["agree"] is v) for v in (True, False, None)}
    items: list[tuple] = [("p", f"{counts[True]} claim(s) agree, {counts[False]} disagree, "
                                f"{counts[None]} cannot be told from this run. Each row's rule is the whole test; "
                                "the claims and rules are one table, introspect.experiments.claims.CLAIMS.")]
    header = ["paper's claim", "paper", "ours", "verdict", "note", "rule"]

    def row(r: Mapping) -> list[str]:
        ours = (r.get("ours_text") or _fmt_value(r["ours"])) + (f" {DAGGER}" if r.get("vae_collapsed") else "")
        return [r["claim"], _fmt_value(r["paper"]), ours, _verdict(r["agree"]), r.get("note") or "",
                r.get("rule") or ""]

    for exp, title in ((2, "Experiment 2 (no noise):"), (3, "Experiment 3 (noisy inputs; paper section "
                                                           "\"Experiment 3\", in words):")):
        group = [r for r in cmp_rows if r.get("experiment", 2) == exp]
        if not group:
            continue
        rules = {str(r["paper"]): r.get("rule") or "" for r in group}
        if len(rules) * 3 <= len(group):  # few rules over many rows: state each once, below the table
            items += [("p", title), ("table", header[:-1], [row(r)[:-1] for r in group]),
                      ("p", "The rules of these rows:"),
                      ("table", ["paper", "rule"], [[k, v] for k, v in rules.items()])]
        else:
            items += [("p", title), ("table", header, [row(r) for r in group])]
    if any(r.get("vae_collapsed") for r in cmp_rows):
        items.append(_footnote(_collapsed_levels(summary), collapse_threshold(summary)))

    ctl = control_gains(summary)
    if ctl:
        def pp(x: Any) -> str:
            return "—" if x is None else f"{x:+.1f} pp"
        lines = []
        for c in ctl:
            lo, hi = c.get("gain_vs_control_ci_pp") or [None, None]
            ci = "" if lo is None or hi is None else f" [{lo:+.1f}, {hi:+.1f}]"
            rem = "—" if c.get("remaining") is None else f"{100 * c['remaining']:.0f} %"
            lines.append([_mark(c["variant"], c.get("vae_collapsed")), pp(c.get("gain_vs_bbrl_pp")),
                          pp(c.get("gain_vs_control_pp")) + ci, rem, _p({"p": c.get("welch_p_vs_control")})])
        items += [("p", "Control (ours, not in the paper): bbrl_scaled feeds the actor-critic the FE's fc2 "
                        "standardised with the VAE file's input statistics. Of each internal-state variant's gain "
                        "over bbrl (mean success over training, percentage points), this much remains over the "
                        "control; what does not remain is explained by input scaling alone."),
                  ("table", ["variant", "gain vs bbrl", "gain vs control [CI]", "share of the gain that remains",
                             "Welch p vs control"], lines)]
    return items


def _exp1_items(summary: Mapping, figures: Sequence[Path]) -> list[tuple]:
    items: list[tuple] = []
    exp1 = summary.get("experiment1")
    if exp1:
        items.append(("p", "The t-SNE of the VAE latent space (paper Fig. 4) is in the figures below. How well "
                           f"behaviours separate, on the {_fmt_value(exp1.get('rows'))} validation rows (episodes "
                           "the VAE never trained on): 5-fold cross-validated k-NN accuracy of the behaviour label "
                           "(chance: the largest class's share) and the silhouette score (−1 to 1; ≈ 0: no clean "
                           "clusters), for the 50-d latent means and for the raw 256 activations."))
        rows = []
        for key, name in (("latent", "VAE latent means (50)"), ("raw_activations", "raw activations (256)")):
            sc = exp1.get(key) or {}
            acc, sd = sc.get("knn_accuracy"), sc.get("knn_accuracy_std")
            rows.append([name, "—" if acc is None else f"{acc:.3f}" + ("" if sd is None else f" ± {sd:.3f}"),
                         "—" if sc.get("chance") is None else f"{sc['chance']:.3f}",
                         "—" if sc.get("silhouette") is None else f"{sc['silhouette']:.3f}"])
        items.append(("table", ["representation", "k-NN accuracy", "chance", "silhouette"], rows))
    health = _vae_health_items(summary)
    if health:
        rows = []
        for k, h in health:
            collapsed = vae_collapsed(summary, float(str(k).replace("noise_", "")))
            r2 = h.get("recon_r2")
            std = h.get("standardize", h.get("standardized"))
            rows.append([_noise_text(k), f"{h.get('active_units', '—')} of {h.get('latent', '—')}",
                         "—" if r2 is None else f"{r2:.3f}",
                         "—" if not h.get("kl_per_dim") else f"{sum(x or 0 for x in h['kl_per_dim']):.2f}",
                         "YES" if collapsed else "no", "—" if std is None else ("yes" if std else "no"),
                         _fmt_value(h.get("rows"))])
        items += [("p", "VAE health, one VAE per noise level. Active units: latent dimensions whose variance over "
                        f"the data of E[z|x] exceeds {health[0][1].get('threshold', 0.01):g} (Burda et al. 2016); "
                        "reconstruction R²: 1 − SSE/SST of the reconstruction from the mean, against predicting "
                        f"each dimension's mean (0: no better); collapsed: fewer than {collapse_threshold(summary)} active "
                        "units."),
                  ("table", ["noise", "active units", "recon R²", "total KL (nats)", "collapsed",
                             "standardised input", "rows"], rows)]
        kl = [f for f in figures if f.stem == "vae_kl_per_dim"]
        if kl:
            items.append(("figure", kl[0]))
    return items or [("p", "No VAE health or t-SNE result in this summary.")]


def _cost_items(summary: Mapping) -> list[tuple]:
    items: list[tuple] = []
    cost = summary.get("sweep_cost") or {}
    if cost:
        kinds = cost.get("by_kind") or {}
        rows = [[k, _fmt_value(b.get("count")), _fmt_value(b.get("core_seconds")), _pct(b.get("share")),
                 _fmt_value(b.get("env_steps"))]
                for k, b in sorted(kinds.items(), key=lambda kv: -(kv[1].get("core_seconds") or 0))]
        items.append(("p", f"Sweep wall time {_wall(cost.get('wall_seconds'))} on {_fmt_value(cost.get('workers'))} "
                           f"worker(s); {_fmt_value(cost.get('busy_core_seconds'))} busy core-seconds "
                           f"(efficiency {_pct(cost.get('efficiency'))}: busy core-seconds / (workers × wall)); "
                           f"physics (MuJoCo stepping) {_fmt_value(cost.get('physics_seconds'))} s, "
                           f"{_pct(cost.get('physics_ratio'))} of workers × wall. Per kind of job: its "
                           "core-seconds (the jobs' wall time) and share of the busy core-seconds."))
        if rows:
            items.append(("table", ["job kind", "jobs", "core-seconds", "share", "env steps"], rows))
    machine = summary.get("machine") or {}
    if machine:
        text = "; ".join(f"{k}: {v}" for k, v in machine.items()) if isinstance(machine, Mapping) else str(machine)
        items.append(("p", f"Machine: {text}."))
    return items


def _sections(summary: Mapping, figures: Sequence[Path], meta: Mapping) -> list[tuple[str, list[tuple]]]:
    """The report as [(heading, [("p", text) | ("table", header, rows) | ("figure", path) | ("figures",)])]."""
    secs: list[tuple[str, list[tuple]]] = []
    collapsed = _collapsed_levels(summary)
    if collapsed:
        secs.append(("⚠ Warning: collapsed VAE", [("p", f"WARNING: the VAE at noise {', '.join(collapsed)} is "
                     f"collapsed (fewer than {collapse_threshold(summary)} active latent units): its posterior is "
                     "(almost) N(0, I) for every input, so the internal state carries no information. Every "
                     f"number of a variant that reads it (all but bbrl) is marked {DAGGER}.")]))

    meta_keys = ["preset", "wall_time", "command", "machine", "date"]
    names = {"preset": "preset", "wall_time": "wall time", "command": "command", "machine": "machine", "date": "date"}
    rows = []
    for k in meta_keys + sorted(k for k in meta if k not in meta_keys):
        val = meta.get(k)
        rows.append([names.get(k, k), _wall(val) if k == "wall_time" else ("—" if val is None else str(val))])
    n_runs = summary.get("n_runs") or {}
    incomplete = sum(str(f.get("reason", "")).startswith("incomplete") or ": incomplete:" in str(f.get("reason", ""))
                     for f in (summary.get("failed") or []) if isinstance(f, Mapping))
    rows.append(["runs used / failed", f"{n_runs.get('used', 0)} / {n_runs.get('failed', 0)}"
                 + (f" ({incomplete} of them incomplete)" if incomplete else "")])
    secs.append(("Run", [("table", ["", ""], rows)]))

    secs.append(("How close are we to the paper", _claims_items(summary)))
    secs.append(("Experiment 1: learning internal states", _exp1_items(summary, figures)))

    def noise_collapsed(blk: Mapping) -> bool:
        return vae_collapsed(summary, float(blk.get("noise") or 0.0))

    exp2 = summary.get("experiment2")
    if exp2:
        c = noise_collapsed(exp2)
        h, r = _variant_table(exp2, full=True, collapsed=c)
        items = [("p", f"Noise {100 * float(exp2.get('noise', 0)):g} %. Success in %, 95 % bootstrap CIs over seeds "
                       "in brackets; gains in percentage points (pp). Welch's t-test compares per-seed mean "
                       "success over training against bbrl (and against the control, bbrl_scaled). Seeds "
                       "reaching 80 %: on their own evaluation curve; locked: see Methods."), ("table", h, r)]
        vd = _value_diff_table(exp2, collapsed=c)
        if vd:
            items += [("p", "Differences from bbrl (final success, mean state values over training):"),
                      ("table", *vd)]
        if c:
            items.append(_footnote(collapsed, collapse_threshold(summary)))
        secs.append(("Experiment 2: internal-state variants", items))
    else:
        secs.append(("Experiment 2: internal-state variants", [("p", "Not run in this sweep.")]))

    exp3 = summary.get("experiment3")
    if exp3 and exp3.get("by_noise"):
        header = ["noise"]
        rows = []
        any_c = False
        for k in sorted(exp3["by_noise"], key=float):
            blk = exp3["by_noise"][k]
            c = noise_collapsed(blk)
            any_c = any_c or c
            h, r = _variant_table(blk, full=False, collapsed=c)
            header = ["noise"] + h
            rows += [[f"{100 * float(k):g} %"] + row for row in r]
        items = [("table", header, rows)] + ([_footnote(collapsed, collapse_threshold(summary))] if any_c else [])
        secs.append(("Experiment 3: robustness to noise", items))
    else:
        secs.append(("Experiment 3: robustness to noise", [("p", "Not run in this sweep.")]))

    cost = _cost_items(summary)
    if cost:
        secs.append(("Where the time went", cost))

    failed = summary.get("failed") or []
    if failed:
        secs.append((f"Failed runs ({len(failed)}, excluded from all statistics)", [(
            "table", ["experiment", "noise", "variant", "run directory", "reason"],
            [[FAILED_LABEL + str(f.get("experiment")), _fmt_value(f.get("noise")), str(f.get("variant")),
              str(f.get("run_dir")), str(f.get("reason"))] for f in failed])]))

    extra = summary.get("unplanned_runs") or []
    if extra:
        secs.append((f"Run folders this preset does not plan ({len(extra)}, not used)",
                     [("p", ", ".join(map(str, extra)))]))

    placed = {it[1] for _, its in secs for it in its if it[0] == "figure"}
    rest = [f for f in figures if f not in placed]
    secs.append(("Figures", [("figures", rest)] if rest else [("p", "No figures.")]))
    secs.append(("Methods", [("p",
        "Each seed is one sample. Curves show mean ± sample std over seeds, each seed's own curve as a thin "
        "line. Confidence intervals are 95 % "
        "percentile bootstrap intervals (scipy.stats.bootstrap, 10 000 resamples, fixed seed); a single "
        "seed or constant values give a zero-width interval. Episodes to 80 % is the first evaluation "
        "episode where the mean success curve reaches 80 %; its CI is over the per-seed values of the "
        "seeds that reached 80 % (seeds that never reached it count as missing). Final success is the "
        "last evaluation point; mean success is each seed's mean over its evaluation curve. State values "
        "are each seed's mean critic value at a decision point over the training episodes that reached it."),
        ("p", f"Locked seeds: {LOCK_RULE.replace('the threshold', '80 %')} (behaviour indices: 0 approach, "
              "1 grasp, 2 retract; the train.csv \"behaviours\" column). Such a seed settled on a wrong order "
              "of behaviours and stopped exploring.")]))
    return secs


def _rel(path: Path, run_dir: Path) -> str:
    try:
        return path.resolve().relative_to(run_dir.resolve()).as_posix()
    except ValueError:
        return f"figures/{path.name}"


def _md_cell(x: str) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def _render_md(title: str, secs, figures: Sequence[Path], run_dir: Path) -> str:
    out = [f"# {title}", ""]
    for heading, items in secs:
        out += [f"## {heading}", ""]
        for it in items:
            if it[0] == "p":
                out += [it[1], ""]
            elif it[0] == "table":
                header, rows = it[1], it[2]
                out.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
                out.append("|" + "|".join("---" for _ in header) + "|")
                out += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
                out.append("")
            elif it[0] in ("figure", "figures"):
                for f in ([it[1]] if it[0] == "figure" else it[1]):
                    cap = _figure_caption(f)
                    out += [f"![{f.stem}]({_rel(f, run_dir)})", "", f"*{cap}*", ""]
    return "\n".join(out).rstrip() + "\n"


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ddd;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.88em}
th,td{border:1px solid #ccc;padding:.3em .55em;text-align:left;vertical-align:top}
th{background:#f3f3f3}
td.agree{background:#e3f6e3;font-weight:600}td.disagree{background:#fbe3e3;font-weight:600}
td.cannot-tell{background:#f3f3f3;color:#666;font-weight:600}td.failed{color:#b00;font-weight:600}
p.warning{background:#fff3cd;border:1px solid #e0b000;padding:.5em .8em;font-weight:600}
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.9em;color:#444;margin-top:.3em}
code{background:#f6f6f6;padding:0 .2em}
"""


def _data_uri(path: Path) -> str:
    mime = _MIME.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _render_html(title: str, secs, figures: Sequence[Path]) -> str:
    e = html.escape
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           '<meta name="viewport" content="width=device-width, initial-scale=1">',
           f"<title>{e(title)}</title><style>{_CSS}</style></head><body>", f"<h1>{e(title)}</h1>"]
    for heading, items in secs:
        out.append(f"<h2>{e(heading)}</h2>")
        for it in items:
            if it[0] == "p":
                cls = ' class="warning"' if it[1].startswith("WARNING") else ""
                out.append(f"<p{cls}>{e(it[1])}</p>")
            elif it[0] == "table":
                header, rows = it[1], it[2]
                out.append("<table>")
                if any(header):
                    out.append("<tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>")
                for row in rows:
                    cells = []
                    for c in row:
                        cls = {"agree": "agree", "disagree": "disagree", "cannot tell": "cannot-tell"}.get(c)
                        if cls is None and str(c).startswith(FAILED_LABEL):
                            cls = "failed"
                        attr = f' class="{cls}"' if cls else ""
                        cells.append(f"<td{attr}>{e(str(c))}</td>")
                    out.append("<tr>" + "".join(cells) + "</tr>")
                out.append("</table>")
            elif it[0] in ("figure", "figures"):
                for f in ([it[1]] if it[0] == "figure" else it[1]):
                    out.append(f'<figure><img alt="{e(f.stem)}" src="{_data_uri(f)}">'
                               f"<figcaption><b>{e(f.stem)}</b> — {e(_figure_caption(f))}</figcaption></figure>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write_report(run_dir: str | Path, summary: Mapping, figures: Sequence[str | Path],
                 meta: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``run_dir/report.html`` (self-contained) and ``run_dir/report.md``
    (figures referenced as ``figures/NAME.png``). ``meta`` may hold ``preset``,
    ``wall_time`` (seconds or text), ``command``, ``machine``, ``date`` and any
    other key (shown as is). Missing figure files are left out. Deterministic
    for a given summary, meta and figure files."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    meta = dict(meta or {})
    figs = [Path(f) for f in figures if Path(f).is_file()]
    title = "Intrinsic Robotic Introspection — reproduction report"
    if meta.get("preset"):
        title += f" (preset: {meta['preset']})"
    secs = _sections(summary, figs, meta)
    html_path, md_path = run_dir / REPORT_HTML, run_dir / REPORT_MD
    atomic_write_text(md_path, _render_md(title, secs, figs, run_dir))
    atomic_write_text(html_path, _render_html(title, secs, figs))
    return html_path, md_path


def write_summary(run_dir: str | Path, summary: Mapping) -> Path:
    """Write ``run_dir/summary.json`` atomically (sorted keys, NaN → null)."""
    path = Path(run_dir) / SUMMARY_JSON
    atomic_write_text(path, json.dumps(to_jsonable(summary), indent=1, sort_keys=True, allow_nan=False) + "\n")
    return path


def build_report(run_dir: str | Path, summary: Mapping, meta: Mapping[str, Any] | None = None,
                 extra_images: Mapping[str, str | Path | None] | None = None) -> tuple[Path, Path]:
    """``make_figures`` into ``run_dir/figures`` then ``write_report``."""
    figures = make_figures(summary, Path(run_dir) / "figures", extra_images)
    return write_report(run_dir, summary, figures, meta)
