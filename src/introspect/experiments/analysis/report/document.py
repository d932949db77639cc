"""The report as a document of typed blocks, built from a sweep summary: what it says, not how it looks
(``render`` writes it as Markdown and as HTML)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from introspect.experiments.analysis.claims import ClaimRow, control_gains, evaluate_claims
from introspect.experiments.analysis.meta import RunMeta
from introspect.experiments.analysis.report.blocks import (
    DAGGER,
    FAILED_LABEL,
    VERDICTS,
    Block,
    Cell,
    Document,
    Figure,
    Paragraph,
    Section,
    Table,
)
from introspect.experiments.analysis.report.draws import draws_items
from introspect.experiments.analysis.report.experiment4 import experiment4_items
from introspect.experiments.analysis.report.figures import caption
from introspect.experiments.analysis.report.numbers import (
    diff_pp,
    episodes_to_threshold,
    episodes_to_threshold_seeds,
    number_ci,
    p_value,
    percent,
    percent_ci,
    value_text,
    wall_time,
)
from introspect.experiments.analysis.report.reading import in_report_order, noise_text, variant_label
from introspect.experiments.analysis.results import DECISION_POINTS
from introspect.experiments.analysis.stats import LOCK_RULE
from introspect.experiments.analysis.summary import (
    BASELINE,
    CONTROL,
    GroupSummary,
    NoiseBlock,
    SweepSummary,
)
from introspect.introspection.records import SeparationScores

__all__ = ["DAGGER", "FAILED_LABEL", "VERDICTS", "Block", "Document", "Figure", "Paragraph", "Section", "Table",
           "build_document"]

# --------------------------------------------------------------------------- table helpers


def _mark(v: str, collapsed: bool) -> str:
    """The variant's label, with † when it reads a collapsed VAE (every variant but bbrl)."""
    return f"{variant_label(v)} {DAGGER}" if collapsed and v != BASELINE else variant_label(v)


def _seed_counts(g: GroupSummary) -> tuple[str, str]:
    o = g.seed_outcomes
    locked = f"{o.locked}/{o.n}" + (f" ({o.undecided} too short to tell)" if o.undecided else "")
    return f"{o.reached}/{o.n}", locked


def _variant_table(block: NoiseBlock, full: bool, collapsed: bool = False) -> Table:
    variants, welch, diffs = block.variants, block.welch_vs_bbrl, block.differences_vs_bbrl
    ctl = CONTROL in variants
    welch_c, diffs_c = block.welch_vs_bbrl_scaled, block.differences_vs_bbrl_scaled
    header = ["variant", "seeds", "episodes to 80 % (mean curve)", "per-seed episodes to 80 % [CI]",
              "seeds reaching 80 %", "locked seeds", "final success [CI]", "mean success [CI]"]
    if full:
        header += [f"mean V({d}) [CI]" for d in DECISION_POINTS]
    header += ["gain vs bbrl (mean success)", "Welch p vs bbrl"]
    if ctl:
        header += ["gain vs control (mean success)", "Welch p vs control"]
    rows = []
    for v in in_report_order(variants):
        g = variants[v]
        row = [_mark(v, collapsed), str(g.n_seeds), episodes_to_threshold(g), episodes_to_threshold_seeds(g),
               *_seed_counts(g), percent_ci(g.final_success), percent_ci(g.mean_success)]
        if full:
            row += [number_ci(g.state_values.get(d)) for d in DECISION_POINTS]
        if v == BASELINE:
            row += ["(baseline)", "(baseline)"]
        else:
            row += [diff_pp(diffs[v].mean_success_gain if v in diffs else None),
                    p_value(welch[v].p if v in welch else None)]
        if ctl:
            row += (["(control)", "(control)"] if v == CONTROL else ["—", "—"] if v == BASELINE else
                    [diff_pp(diffs_c[v].mean_success_gain if v in diffs_c else None),
                     p_value(welch_c[v].p if v in welch_c else None)])
        rows.append(row)
    return Table(header, rows)


def _value_diff_table(block: NoiseBlock, collapsed: bool = False) -> Table | None:
    diffs = block.differences_vs_bbrl
    if not diffs:
        return None
    header = ["variant", "final success gain [CI]"] + [f"Δ mean V({d}) [CI]" for d in DECISION_POINTS]
    rows = []
    for v in in_report_order(diffs):
        d = diffs[v]
        row = [_mark(v, collapsed), diff_pp(d.final_success_gain)]
        for p in DECISION_POINTS:
            x = d.state_value_diff.get(p)
            if x is None or x.diff is None:
                row.append("—")
            else:
                lo, hi = x.ci or (None, None)
                ci = "" if lo is None or hi is None else f" [{lo:+.2f}, {hi:+.2f}]"
                row.append(f"{x.diff:+.2f}{ci}")
        rows.append(row)
    return Table(header, rows)


def _or_dash(x: Any, fmt: str = "") -> str:
    """A recorded number (formatted with ``fmt``), "—" where the record has none."""
    return "—" if x is None else f"{x:{fmt}}"


def _footnote(noises: Sequence[str], below: int) -> Paragraph:
    return Paragraph(f"{DAGGER} Reads a collapsed VAE (noise {', '.join(noises)}: fewer than {below} "
                     "active latent units, see Experiment 1): this number measures a degenerate, (almost) "
                     "information-free input, not the paper's internal state.")


def _collapsed_levels(summary: SweepSummary) -> list[str]:
    return [noise_text(vae.noise) for vae in summary.vae or [] if summary.vae_collapsed(vae.noise)]


# --------------------------------------------------------------------------- the sections


def _claims_items(summary: SweepSummary) -> list[Block]:
    cmp_rows = evaluate_claims(summary)
    counts = {v: sum(1 for r in cmp_rows if r.agree is v) for v in (True, False, None)}
    needs = Counter(r.need.value if r.need else "a summary it can read" for r in cmp_rows if r.agree is None)
    why = f" ({', '.join(f'{n} need {need}' for need, n in needs.most_common())})" if needs else ""
    items: list[Block] = [Paragraph(f"{counts[True]} claim(s) agree, {counts[False]} disagree; {counts[None]} "
                                    f"cannot be told at this scale{why}. Each row's rule is the whole test; "
                                    "the claims and rules are one table, "
                                    "introspect.experiments.analysis.claims.CLAIMS.")]
    header = ["paper's claim", "paper", "ours", "verdict", "note", "rule"]

    def row(r: ClaimRow) -> list[str | Cell]:
        ours = (r.ours_text or value_text(r.ours)) + (f" {DAGGER}" if r.vae_collapsed else "")
        return [r.claim, value_text(r.paper), ours, Cell.verdict(r.agree), r.note or "", r.rule or ""]

    for exp, title in ((2, "Experiment 2 (no noise):"), (3, "Experiment 3 (noisy inputs; paper section "
                                                           "\"Experiment 3\", in words):")):
        group = [r for r in cmp_rows if r.experiment == exp]
        if not group:
            continue
        rules = {str(r.paper): r.rule or "" for r in group}
        if len(rules) * 3 <= len(group):  # few rules over many rows: state each once, below the table
            items += [Paragraph(title), Table(header[:-1], [row(r)[:-1] for r in group]),
                      Paragraph("The rules of these rows:"),
                      Table(["paper", "rule"], [[k, v] for k, v in rules.items()])]
        else:
            items += [Paragraph(title), Table(header, [row(r) for r in group])]
    if any(r.vae_collapsed for r in cmp_rows):
        items.append(_footnote(_collapsed_levels(summary), summary.collapse_threshold))

    ctl = control_gains(summary)
    if ctl:
        def pp(x: float | None) -> str:
            return "—" if x is None else f"{x:+.1f} pp"
        lines = []
        for c in ctl:
            lo, hi = c.gain_vs_control_ci_pp or (None, None)
            ci = "" if lo is None or hi is None else f" [{lo:+.1f}, {hi:+.1f}]"
            rem = "—" if c.remaining is None else f"{100 * c.remaining:.0f} %"
            lines.append([_mark(c.variant, c.vae_collapsed), pp(c.gain_vs_bbrl_pp),
                          pp(c.gain_vs_control_pp) + ci, rem, p_value(c.welch_p_vs_control)])
        items += [Paragraph("Control (ours, not in the paper): bbrl_scaled feeds the actor-critic the FE's fc2 "
                            "standardised with the VAE file's input statistics. Of each internal-state variant's "
                            "gain over bbrl (mean success over training, percentage points), this much remains over "
                            "the control; what does not remain is explained by input scaling alone."),
                  Table(["variant", "gain vs bbrl", "gain vs control [CI]", "share of the gain that remains",
                         "Welch p vs control"], lines)]
    return items


def _scores_row(name: str, sc: SeparationScores | None) -> list[str]:
    if sc is None:
        return [name, "—", "—", "—"]
    acc, sd = sc.knn_accuracy, sc.knn_accuracy_std
    return [name, "—" if acc is None else f"{acc:.3f}" + ("" if sd is None else f" ± {sd:.3f}"),
            _or_dash(sc.chance, ".3f"), _or_dash(sc.silhouette, ".3f")]


def _exp1_items(summary: SweepSummary, figures: Sequence[Path]) -> list[Block]:
    items: list[Block] = []
    exp1 = summary.experiment1
    if exp1 is not None:
        items.append(Paragraph("The t-SNE of the VAE latent space (paper Fig. 4) is in the figures below. How "
                               f"well behaviours separate, on the {value_text(exp1.rows)} validation rows "
                               "(episodes the VAE never trained on): 5-fold cross-validated k-NN accuracy of the "
                               "behaviour label (chance: the largest class's share) and the silhouette score (−1 to "
                               "1; ≈ 0: no clean clusters), for the 50-d latent means and for the raw 256 "
                               "activations."))
        rows = [_scores_row("VAE latent means (50)", exp1.latent),
                _scores_row("raw activations (256)", exp1.raw_activations)]
        items.append(Table(["representation", "k-NN accuracy", "chance", "silhouette"], rows))
    health = summary.vae or []
    if health:
        rows = []
        for vae in health:
            h, collapsed = vae.health, summary.vae_collapsed(vae.noise)
            r2 = h.recon_r2
            std = h.standardize if h.standardize is not None else h.standardized
            rows.append([noise_text(vae.noise), f"{_or_dash(h.active_units)} of {_or_dash(h.latent)}",
                         "—" if r2 is None else f"{r2:.3f}",
                         "—" if not h.kl_per_dim else f"{sum(x or 0 for x in h.kl_per_dim):.2f}",
                         "YES" if collapsed else "no", "—" if std is None else ("yes" if std else "no"),
                         value_text(h.rows)])
        active_above = health[0].health.threshold
        items += [Paragraph("VAE health, one VAE per noise level. Active units: latent dimensions whose variance "
                            f"over the data of E[z|x] exceeds {0.01 if active_above is None else active_above:g} "
                            "(Burda et al. "
                            "2016); reconstruction R²: 1 − SSE/SST of the reconstruction from the mean, against "
                            "predicting each dimension's mean (0: no better); collapsed: fewer than "
                            f"{summary.collapse_threshold} active units."),
                  Table(["noise", "active units", "recon R²", "total KL (nats)", "collapsed",
                         "standardised input", "rows"], rows)]
        kl = [f for f in figures if f.stem == "vae_kl_per_dim"]
        if kl:
            items.append(Figure(kl[0], caption(kl[0])))
    return items or [Paragraph("No VAE health or t-SNE result in this summary.")]


def _cost_items(summary: SweepSummary) -> list[Block]:
    items: list[Block] = []
    cost = summary.sweep_cost
    if cost is not None:
        rows = [[k, value_text(b.count), value_text(b.core_seconds), percent(b.share), value_text(b.env_steps)]
                for k, b in sorted(cost.by_kind.items(), key=lambda kv: -(kv[1].core_seconds or 0))]
        items.append(Paragraph(f"Sweep wall time {wall_time(cost.wall_seconds)} on "
                               f"{value_text(cost.workers)} worker(s); "
                               f"{value_text(cost.busy_core_seconds)} busy core-seconds (efficiency "
                               f"{percent(cost.efficiency)}: busy core-seconds / (workers × wall)); "
                               f"physics (MuJoCo stepping) {value_text(cost.physics_seconds)} s, "
                               f"{percent(cost.physics_ratio)} of workers × wall. Per kind of job: its "
                               "core-seconds (the jobs' wall time) and share of the busy core-seconds."))
        if rows:
            items.append(Table(["job kind", "jobs", "core-seconds", "share", "env steps"], rows))
    machine = summary.machine or {}
    if machine:
        text = "; ".join(f"{k}: {v}" for k, v in machine.items()) if isinstance(machine, Mapping) else str(machine)
        items.append(Paragraph(f"Machine: {text}."))
    return items


def _sections(summary: SweepSummary, figures: Sequence[Path], meta: RunMeta) -> list[Section]:
    """The report's sections, in order; the figures no section shows come in the "Figures" section."""
    secs: list[Section] = []
    collapsed = _collapsed_levels(summary)
    if collapsed:
        secs.append(Section("⚠ Warning: collapsed VAE", [Paragraph(
            f"WARNING: the VAE at noise {', '.join(collapsed)} is collapsed (fewer than "
            f"{summary.collapse_threshold} active latent units): its posterior is (almost) N(0, I) for every "
            "input, so the internal state carries no information. Every number of a variant that reads it (all "
            f"but bbrl) is marked {DAGGER}.", warning=True)]))

    rows: list[list[str | Cell]] = [["preset", _or_dash(meta.preset)], ["wall time", wall_time(meta.wall_time)],
                                    ["command", _or_dash(meta.command)], ["machine", _or_dash(meta.machine)],
                                    ["date", _or_dash(meta.date)]]
    if meta.sessions is not None:
        rows.append(["sessions (the wall time is their sum)", str(meta.sessions)])
    incomplete = sum(bool(f.incomplete) for f in summary.failed)
    rows.append(["runs used / failed", f"{summary.n_runs.used} / {summary.n_runs.failed}"
                 + (f" ({incomplete} of them incomplete)" if incomplete else "")])
    secs.append(Section("Run", [Table(["", ""], rows)]))

    secs.append(Section("How close are we to the paper", _claims_items(summary)))
    secs.append(Section("Experiment 1: learning internal states", _exp1_items(summary, figures)))

    def noise_collapsed(blk: NoiseBlock) -> bool:
        return summary.vae_collapsed(blk.noise)

    exp2 = summary.experiment2
    if exp2 is not None:
        c = noise_collapsed(exp2)
        items: list[Block] = [Paragraph(f"Noise {100 * float(exp2.noise):g} %. Success in %, 95 % bootstrap CIs over "
                           "seeds in brackets; gains in percentage points (pp). Welch's t-test compares per-seed "
                           "mean success over training against bbrl (and against the control, bbrl_scaled). Seeds "
                           "reaching 80 %: on their own evaluation curve; locked: see Methods."),
                 _variant_table(exp2, full=True, collapsed=c)]
        vd = _value_diff_table(exp2, collapsed=c)
        if vd:
            items += [Paragraph("Differences from bbrl (final success, mean state values over training):"), vd]
        if c:
            items.append(_footnote(collapsed, summary.collapse_threshold))
        items += draws_items(summary)
        secs.append(Section("Experiment 2: internal-state variants", items))
    else:
        secs.append(Section("Experiment 2: internal-state variants", [Paragraph("Not run in this sweep.")]))

    exp3 = summary.experiment3
    if exp3 is not None and exp3.by_noise:
        header = ["noise"]
        exp3_rows: list[list[str | Cell]] = []
        any_c = False
        for blk in exp3.by_noise:
            c = noise_collapsed(blk)
            any_c = any_c or c
            table = _variant_table(blk, full=False, collapsed=c)
            header = ["noise"] + list(table.header)
            exp3_rows += [[noise_text(blk.noise), *row] for row in table.rows]
        items = [Table(header, exp3_rows)]
        if any_c:
            items.append(_footnote(collapsed, summary.collapse_threshold))
        secs.append(Section("Experiment 3: robustness to noise", items))
    else:
        secs.append(Section("Experiment 3: robustness to noise", [Paragraph("Not run in this sweep.")]))

    if summary.experiment4 is not None:
        secs.append(Section("Experiment 4 (ours, not in the paper): can the robot tell its own condition?",
                            experiment4_items(summary.experiment4, figures)))

    cost = _cost_items(summary)
    if cost:
        secs.append(Section("Where the time went", cost))

    failed = summary.failed
    faults = {j.output: j for j in summary.failed_jobs or []}

    def reason(f) -> str:  # the run's own diagnostic, and its job's fault where that says more
        job = faults.get(str(f.run_dir))
        return str(f.reason) if job is None or job.message in str(f.reason) else f"{f.reason} (job: {job.error})"

    if failed:
        secs.append(Section(f"Failed runs ({len(failed)}, excluded from all statistics)", [Table(
            ["experiment", "noise", "variant", "run directory", "reason"],
            [[Cell.failed(str(f.experiment)), value_text(f.noise), str(f.variant), str(f.run_dir), reason(f)]
             for f in failed])]))
    shown = {str(f.run_dir) for f in failed}
    jobs = [j for j in summary.failed_jobs or [] if j.output not in shown]
    if jobs:
        secs.append(Section(f"Failed jobs ({len(jobs)})", [
            Paragraph("Jobs that failed when the sweep last ran them; what they make is missing from this report. "
                      "Running the same command again retries them."),
            Table(["job", "kind", "output", "reason"],
                  [[Cell.failed(j.key), j.kind, j.output,
                    j.error + (" (the machine is to blame)" if j.machine else "")] for j in jobs])]))

    extra = summary.unplanned_runs or []
    if extra:
        secs.append(Section(f"Run folders this preset does not plan ({len(extra)}, not used)",
                            [Paragraph(", ".join(map(str, extra)))]))

    placed = {b.path for sec in secs for b in sec.blocks if isinstance(b, Figure)}
    rest = [Figure(f, caption(f)) for f in figures if f not in placed]
    secs.append(Section("Figures", rest or [Paragraph("No figures.")]))
    secs.append(Section("Methods", [Paragraph(
        "Each seed is one sample. Curves show mean ± sample std over seeds, each seed's own curve as a thin "
        "line. Confidence intervals are 95 % "
        "percentile bootstrap intervals (scipy.stats.bootstrap, 10 000 resamples, fixed seed); a single "
        "seed or constant values give a zero-width interval. Episodes to 80 % is the first evaluation "
        "episode where the mean success curve reaches 80 %; its CI is over the per-seed values of the "
        "seeds that reached 80 % (seeds that never reached it count as missing). Final success is the "
        "last evaluation point; mean success is each seed's mean over its evaluation curve. State values "
        "are each seed's mean critic value at a decision point over the training episodes that reached it."),
        Paragraph(f"Locked seeds: {LOCK_RULE.replace('the threshold', '80 %')} (behaviour indices: 0 approach, "
                  "1 grasp, 2 retract; the train.csv \"behaviours\" column). Such a seed settled on a wrong order "
                  "of behaviours and stopped exploring.")]))
    return secs


def build_document(summary: SweepSummary, figures: Sequence[Path], meta: RunMeta) -> Document:
    """The report of a sweep summary; ``figures`` are image files that exist, ``meta`` as for
    :func:`~introspect.experiments.analysis.report.write_report`."""
    title = "Intrinsic Robotic Introspection — reproduction report"
    if meta.preset:
        title += f" (preset: {meta.preset})"
    return Document(title, _sections(summary, figures, meta))
